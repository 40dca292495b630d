"""The generated blocks of the docs, by page (``scripts/results_page.py`` writes them)."""
