"""Reports and plots (matplotlib, Agg backend: works without a display)."""
