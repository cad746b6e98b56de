"""Farm scale on Dask: wedges of bakes (wedge.py) and the one place Dask clients are made
(cluster.py)."""
