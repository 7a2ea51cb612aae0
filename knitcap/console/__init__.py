"""The operator's web console (paper §VII-C): :mod:`~knitcap.console.core` (the loop without the web),
:mod:`~knitcap.console.journal` (every press in the store), :mod:`~knitcap.console.server` (the
FastAPI JSON API and the page), :mod:`~knitcap.console.figures` (the live figures) and ``static/``
(one HTML page, htmx and its small extension; every asset local). See docs/console.md."""
