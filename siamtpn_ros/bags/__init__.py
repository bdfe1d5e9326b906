"""Bags and offline validation: reading/writing rosbag2, replay, scoring, run analysis."""
