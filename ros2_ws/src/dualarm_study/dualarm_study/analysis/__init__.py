"""Metrics, reports and figures computed from run logs or bags, and a headless run written
as a bag (bag_export; numpy only, no middleware)."""
