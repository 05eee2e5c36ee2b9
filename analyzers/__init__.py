"""Analyses of bbs logs: behavior influence, policy comparison, mission metrics, renderers."""
