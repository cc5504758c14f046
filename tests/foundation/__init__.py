"""The foundation: rigid-motion algebra, volumes, fields of view, resampling, frame times, helpers."""
