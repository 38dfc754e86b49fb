"""Offline analysis of run logs: trial segmentation, the study's indices, statistics, report."""
