schema: gcomreg-workflow/1
name: patient_motion
description: >
  Beyond the paper (issue 14): a patient who moves once or twice during one acquisition. The MCAT
  phantom at 1M counts in the heart is acquired over the cardiac 180° arc while it steps from its
  reference pose to a second pose (one step, about 1 cm and 5°) or through two further poses (two
  steps); every replicate draws its own step view(s) and Poisson seed. `gcomreg
  estimate-projections` estimates each segment's rigid motion from the projections, with the
  segments given (the true schedule's timing) and detected from the data; a motion-free
  acquisition per replicate tests that no step is found where there is none. Compared: no
  correction, segments given, segments detected and the true motion - motion errors, detected step
  views, recon-mc RMSE against the true-motion reconstruction, slices and LV polar maps.

vars:
  size: 128            # grid N^3 (400 mm field of view); detector N x N bins
  views: 60            # one head, 60 views over 180 degrees
  arc: 180
  start: 225           # a cardiac 180° arc from LPO 45° to RAO 45°
  iterations: 6        # OSEM of every reconstruction (and of estimate-projections' references)
  subsets: 10
  rounds: 6            # estimate-projections: fit ⇄ recon-mc rounds
  counts: 1M
  replicates: 20       # replicate r: its own step view(s) and seeds, drawn from "${seed}" and r
  seed: 2006

profiles:
  full: {}
  quick: {size: 64, replicates: 5}
  tiny: {size: 32, views: 24, iterations: 4, subsets: 4, rounds: 1, replicates: 2}

steps:
  - id: phantom
    description: the MCAT torso in its reference pose (the μ-map of the first segment, the object's voxels)
    command: simulate phantom
    outputs: {output: phantom}
    args: {name: mcat, size: "${size}", quiet: true}

  - id: states
    description: the motion states (reference, ~1 cm and 5° away, and a third pose) about the heart's centre
    python: gcomreg.studies.patient_motion:states
    inputs: {heart: phantom/heart.nii.gz}
    outputs: {one: states/one.json, two: states/two.json}

  - id: acq
    description: >
      the acquisition of replicate r, as simulate acquisition makes it: one step (`one`), two steps
      (`two`) at views drawn for r (gcomreg.studies.patient_motion.step_views), or no motion (`static`)
    python: gcomreg.studies.patient_motion:acquire
    matrix: {replicate: "${replicates}", case: [one, two, static]}
    inputs: {one: states/one.json, two: states/two.json}
    outputs:
      output: "acq/${case}_r${replicate}.nii.gz"
      schedule: "acq/${case}_r${replicate}_schedule.json"
    params: {replicate: "${replicate}", case: "${case}", size: "${size}", views: "${views}", arc: "${arc}",
             start: "${start}", counts: "${counts}", seed: "${seed}"}

  # ---- estimate-projections: segments given (the true schedule's timing) or detected ----
  - id: est_given
    command: estimate-projections
    matrix: {replicate: "${replicates}", case: [one, two]}
    inputs: {projections: "acq/${case}_r${replicate}.nii.gz", mu: phantom/mu.nii.gz,
             schedule: "acq/${case}_r${replicate}_schedule.json"}
    outputs: {output: "motion/${case}_r${replicate}_given.json"}
    args: {rounds: "${rounds}", iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: est_detect
    command: estimate-projections
    matrix: {replicate: "${replicates}", case: [one, two, static]}
    inputs: {projections: "acq/${case}_r${replicate}.nii.gz", mu: phantom/mu.nii.gz}
    outputs: {output: "motion/${case}_r${replicate}_detect.json",
              schedule-out: "motion/${case}_r${replicate}_detect_schedule.json"}
    args: {rounds: "${rounds}", iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  # ---- reconstructions: no correction, true motion, segments given, segments detected ----
  - id: mc_none
    command: reconstruct
    matrix: {replicate: "${replicates}", case: [one, two]}
    inputs: {projections: "acq/${case}_r${replicate}.nii.gz", mu: phantom/mu.nii.gz}
    outputs: {output: "mc/${case}_r${replicate}_none.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: mc_true
    command: recon-mc
    matrix: {replicate: "${replicates}", case: [one, two]}
    inputs: {projections: "acq/${case}_r${replicate}.nii.gz", schedule: "acq/${case}_r${replicate}_schedule.json",
             mu: phantom/mu.nii.gz}
    outputs: {output: "mc/${case}_r${replicate}_true.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: mc_given
    command: recon-mc
    matrix: {replicate: "${replicates}", case: [one, two]}
    inputs: {projections: "acq/${case}_r${replicate}.nii.gz", schedule: "acq/${case}_r${replicate}_schedule.json",
             states-from: "motion/${case}_r${replicate}_given.json", mu: phantom/mu.nii.gz}
    outputs: {output: "mc/${case}_r${replicate}_given.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: mc_detect
    command: recon-mc
    matrix: {replicate: "${replicates}", case: [one, two]}
    inputs: {projections: "acq/${case}_r${replicate}.nii.gz",
             schedule: "motion/${case}_r${replicate}_detect_schedule.json", mu: phantom/mu.nii.gz}
    outputs: {output: "mc/${case}_r${replicate}_detect.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: report
    python: gcomreg.studies.patient_motion:report
    inputs:
      object: phantom/heart.nii.gz
      activity: phantom/activity.nii.gz
      labels: phantom/labels.nii.gz
      schedule: "${acq.schedule}"
      given: "${est_given.output}"
      detect: "${est_detect.output}"
      none_mc: "${mc_none.output}"
      true_mc: "${mc_true.output}"
      given_mc: "${mc_given.output}"
      detect_mc: "${mc_detect.output}"
    params: {size: "${size}", views: "${views}", rounds: "${rounds}"}
    outputs:
      report: report.md
      results: results.json
      slices: fig_slices.png
      polar: fig_polar.png
