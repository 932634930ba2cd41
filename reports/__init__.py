"""HTML error reports: ``python -m reports`` is the main job (see build.py and html.py)."""
