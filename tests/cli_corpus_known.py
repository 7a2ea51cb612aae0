"""Corpus rows that fail today in commands the corpus' author does not own: id -> owner file.
Each is a strict xfail in tests/test_cli_corpus.py; regenerate with
``python scripts/cli_corpus_table.py --write-known`` after fixes (rows of fixed commands leave)."""

KNOWN_FAILURES: dict[str, str] = {
}
