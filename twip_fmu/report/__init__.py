"""Pictures of results: the animation of a result CSV and the self-contained HTML report."""
