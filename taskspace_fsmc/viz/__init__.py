"""Views of results: matplotlib figures and the Markdown report."""
