"""File formats: NIfTI, DICOM and Interfile images and projections, motion files (JSON), ITK, ANTs
and elastix transforms.

The only package that touches files, and the one place where the LPS (DICOM,
ITK, elastix, STIR) and RAS (NIfTI, gcomreg's world frame) conventions meet.
"""
