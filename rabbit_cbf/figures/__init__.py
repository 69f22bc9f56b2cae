"""Figures from walks, libraries and campaigns (matplotlib, Agg)."""
