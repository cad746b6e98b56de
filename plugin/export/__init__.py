"""Exports of a cache for other tools: USD (usd.py)."""
