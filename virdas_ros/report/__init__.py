"""Session reports: what happened in a recorded assembly session, as markdown, plots and pictures."""
