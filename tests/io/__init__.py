"""File formats: readers, writers, hostile files."""
