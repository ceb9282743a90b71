"""Section V of the paper as reproducible experiments: grids, runner, CSV/PNG/Markdown, claims, report.

``gcs experiments NAME`` (see ``cli``) is the entry point; ``session.Session`` drives one invocation.
"""
