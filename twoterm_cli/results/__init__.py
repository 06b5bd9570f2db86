"""Results (layer 8): statistics, reports and tables, videos, one stored episode's view."""
