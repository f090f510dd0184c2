"""The report: statistics over seeds, figures, and the HTML page."""
