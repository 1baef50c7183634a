"""What many runs say together: `alda report` (statistics, tables, figures, HTML), and
each run's curves."""
