# A small batch: estimate each subject's motion with GCOM points and with principal
# axes, then score both against the truth. See README.md in this folder.
schema: gcomreg-workflow/1
name: batch-example
description: GCOM points and principal axes on one image pair per subject, scored against the truth.

vars:                       # defaults; subjects.csv sets them per subject
  reference: data/s01_ref.nii.gz
  moving: data/s01_mov.nii.gz
  truth: data/s01_truth.json
  methods: [gcom, pa]
  refine: false

profiles:                   # --set profile=refined turns the intensity refinement on
  plain: {}
  refined: {refine: true}
default_profile: plain

steps:
  - id: estimate
    command: estimate       # runs `gcomreg estimate` exactly as in a shell
    matrix: {method: "${methods}"}
    inputs:
      reference: "${reference}"
      moving: ["${moving}"]
    outputs:
      output: "motion_${method}.json"
    args: {method: "${method}", refine: "${refine}", quiet: true}

  - id: score
    python: batch_example_report:score
    inputs:
      motions: "${estimate.output}"      # every expansion, in matrix order
      truth: "${truth}"
      reference: "${reference}"
    outputs:
      scores: scores.json

summary:                    # figures for OUT/summary.csv, one row per subject
  gcom_rotation_error_deg: "scores.json:/gcom/rotation_error_deg"
  gcom_displacement_error_mm: "scores.json:/gcom/mean_displacement_error_mm"
  pa_rotation_error_deg: "scores.json:/pa/rotation_error_deg"
  pa_displacement_error_mm: "scores.json:/pa/mean_displacement_error_mm"
