"""File formats: NIfTI and DICOM images, motion files (JSON), ITK transforms.

The only package that touches files, and the one place where the LPS (DICOM,
ITK) and RAS (NIfTI, gcomreg's world frame) conventions meet.
"""
