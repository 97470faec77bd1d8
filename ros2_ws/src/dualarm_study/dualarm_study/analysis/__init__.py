"""Metrics, reports and figures computed from run logs or bags (numpy only, no middleware)."""
