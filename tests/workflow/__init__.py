"""The workflow runner and batches."""
