"""DICOM: reading, writing, conformance, series assembly."""
