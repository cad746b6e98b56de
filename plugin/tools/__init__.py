"""Tools that read a cache: info and free (cachetools.py), plot (plot.py), preview (preview.py)."""
