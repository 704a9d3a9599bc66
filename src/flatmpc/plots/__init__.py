"""Figures (Matplotlib, Agg backend): the reference (Figs. 8.6–8.7) and flights (8.8–8.9)."""
