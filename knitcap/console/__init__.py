"""The operator's web console (paper §VII-C); see docs/console.md.

:mod:`~knitcap.console.core` (``Console``: the loop without the web, a facade over
:mod:`~knitcap.console.sessions`, :mod:`~knitcap.console.jobs`, :mod:`~knitcap.console.evaluation`,
:mod:`~knitcap.console.views` and :mod:`~knitcap.console.export`), :mod:`~knitcap.console.journal`
(every press in the store), :mod:`~knitcap.console.schema` (the request models, derived from
:mod:`knitcap.learn.config`), :mod:`~knitcap.console.bounds` and :mod:`~knitcap.console.errors`,
:mod:`~knitcap.console.security` (Host, token, Origin, the write header, body limits),
:mod:`~knitcap.console.server` (the FastAPI JSON API and the page), :mod:`~knitcap.console.serve`
(the socket, TLS, uvicorn), :mod:`~knitcap.console.figures` (the live figures) and ``static/``
(one HTML page, htmx and its small extension; every asset local)."""
