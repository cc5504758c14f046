schema: gcomreg-workflow/1
name: patient_motion
description: >
  Beyond the paper (issue 14): a patient who moves once or twice during one acquisition. The MCAT
  phantom at 1M counts in the heart is acquired over the cardiac 180° arc while it steps from its
  reference pose to a second pose (one step, about 1 cm and 5°, at a view that varies between the
  replicates) or through two further poses (two steps). `gcomreg estimate-projections` estimates
  each segment's rigid motion from the projections, with the segments given (the true schedule's
  timing) and detected from the data; motion-free acquisitions (one per replicate) test that no
  step is found where there is none. Compared: no correction, segments given, segments detected and
  the true motion - motion errors, detected step views, recon-mc RMSE against the true-motion
  reconstruction, slices and LV polar maps.

vars:
  size: 128            # grid N^3 (400 mm field of view); detector N x N bins
  views: 60            # one head, 60 views over 180 degrees
  arc: 180
  start: 225           # a cardiac 180° arc from LPO 45° to RAO 45°
  iterations: 6        # OSEM of every reconstruction (and of estimate-projections' references)
  subsets: 10
  rounds: 3            # estimate-projections: fit ⇄ recon-mc rounds
  counts: 1M
  # Replicates: each one-step replicate steps at its own view (and has its own Poisson seed); each
  # two-step replicate at its own pair of views; each motion-free replicate has its own seed.
  one_steps: [15, 22, 30, 38, 45]
  two_steps: ["15,35", "20,40", "25,45"]
  replicates: [0, 1, 2, 3, 4]
  seed: 2006

profiles:
  full: {}
  quick: {size: 64, one_steps: [20, 30, 40], two_steps: ["18,40"], replicates: [0, 1, 2]}
  tiny: {size: 32, views: 24, iterations: 4, subsets: 4, rounds: 1, one_steps: [10], two_steps: ["8,16"],
         replicates: [0]}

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

  - id: acq_one
    description: one step, at the view `step`
    command: simulate acquisition
    matrix: {step: "${one_steps}"}
    inputs: {states: states/one.json}
    outputs:
      output: "acq/one_k${step}.nii.gz"
      schedule-out: "acq/one_k${step}_schedule.json"
      tracker-out: "acq/one_k${step}_tracker.json"
    args: {name: mcat, size: "${size}", views: "${views}", arc-deg: "${arc}", start-deg: "${start}", schedule: step,
           step-at-views: "${step}", counts-heart: "${counts}", seed: "${seed}-one-${step}", quiet: true}

  - id: acq_two
    description: two steps, at the views `steps`
    command: simulate acquisition
    matrix: {steps: "${two_steps}"}
    inputs: {states: states/two.json}
    outputs:
      output: "acq/two_k${steps}.nii.gz"
      schedule-out: "acq/two_k${steps}_schedule.json"
      tracker-out: "acq/two_k${steps}_tracker.json"
    args: {name: mcat, size: "${size}", views: "${views}", arc-deg: "${arc}", start-deg: "${start}", schedule: step,
           step-at-views: "${steps}", counts-heart: "${counts}", seed: "${seed}-two-${steps}", quiet: true}

  - id: acq_static
    description: motion-free acquisitions (the no-false-step check)
    command: simulate acquisition
    matrix: {replicate: "${replicates}"}
    outputs:
      output: "acq/static_r${replicate}.nii.gz"
      schedule-out: "acq/static_r${replicate}_schedule.json"
      tracker-out: "acq/static_r${replicate}_tracker.json"
    args: {name: mcat, size: "${size}", views: "${views}", arc-deg: "${arc}", start-deg: "${start}", position: 1,
           counts-heart: "${counts}", seed: "${seed}-static-${replicate}", quiet: true}

  # ---- estimate-projections: segments given (the true schedule's timing) or detected ----
  - id: est_one_given
    command: estimate-projections
    matrix: {step: "${one_steps}"}
    inputs: {projections: "acq/one_k${step}.nii.gz", mu: phantom/mu.nii.gz, schedule: "acq/one_k${step}_schedule.json"}
    outputs: {output: "motion/one_k${step}_given.json"}
    args: {rounds: "${rounds}", iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: est_one_detect
    command: estimate-projections
    matrix: {step: "${one_steps}"}
    inputs: {projections: "acq/one_k${step}.nii.gz", mu: phantom/mu.nii.gz}
    outputs: {output: "motion/one_k${step}_detect.json", schedule-out: "motion/one_k${step}_detect_schedule.json"}
    args: {rounds: "${rounds}", iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: est_two_given
    command: estimate-projections
    matrix: {steps: "${two_steps}"}
    inputs: {projections: "acq/two_k${steps}.nii.gz", mu: phantom/mu.nii.gz,
             schedule: "acq/two_k${steps}_schedule.json"}
    outputs: {output: "motion/two_k${steps}_given.json"}
    args: {rounds: "${rounds}", iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: est_two_detect
    command: estimate-projections
    matrix: {steps: "${two_steps}"}
    inputs: {projections: "acq/two_k${steps}.nii.gz", mu: phantom/mu.nii.gz}
    outputs: {output: "motion/two_k${steps}_detect.json", schedule-out: "motion/two_k${steps}_detect_schedule.json"}
    args: {rounds: "${rounds}", iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: est_static
    command: estimate-projections
    matrix: {replicate: "${replicates}"}
    inputs: {projections: "acq/static_r${replicate}.nii.gz", mu: phantom/mu.nii.gz}
    outputs: {output: "motion/static_r${replicate}_detect.json"}
    args: {rounds: "${rounds}", iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  # ---- reconstructions: no correction, true motion, segments given, segments detected ----
  - id: mc_one_none
    command: reconstruct
    matrix: {step: "${one_steps}"}
    inputs: {projections: "acq/one_k${step}.nii.gz", mu: phantom/mu.nii.gz}
    outputs: {output: "mc/one_k${step}_none.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: mc_one_true
    command: recon-mc
    matrix: {step: "${one_steps}"}
    inputs: {projections: "acq/one_k${step}.nii.gz", motion: "acq/one_k${step}_schedule.json", mu: phantom/mu.nii.gz}
    outputs: {output: "mc/one_k${step}_true.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: mc_one_given
    command: recon-mc
    matrix: {step: "${one_steps}"}
    inputs: {projections: "acq/one_k${step}.nii.gz", motion: "acq/one_k${step}_schedule.json",
             states-from: "motion/one_k${step}_given.json", mu: phantom/mu.nii.gz}
    outputs: {output: "mc/one_k${step}_given.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: mc_one_detect
    command: recon-mc
    matrix: {step: "${one_steps}"}
    inputs: {projections: "acq/one_k${step}.nii.gz", motion: "motion/one_k${step}_detect_schedule.json",
             mu: phantom/mu.nii.gz}
    outputs: {output: "mc/one_k${step}_detect.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: mc_two_none
    command: reconstruct
    matrix: {steps: "${two_steps}"}
    inputs: {projections: "acq/two_k${steps}.nii.gz", mu: phantom/mu.nii.gz}
    outputs: {output: "mc/two_k${steps}_none.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: mc_two_true
    command: recon-mc
    matrix: {steps: "${two_steps}"}
    inputs: {projections: "acq/two_k${steps}.nii.gz", motion: "acq/two_k${steps}_schedule.json", mu: phantom/mu.nii.gz}
    outputs: {output: "mc/two_k${steps}_true.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: mc_two_given
    command: recon-mc
    matrix: {steps: "${two_steps}"}
    inputs: {projections: "acq/two_k${steps}.nii.gz", motion: "acq/two_k${steps}_schedule.json",
             states-from: "motion/two_k${steps}_given.json", mu: phantom/mu.nii.gz}
    outputs: {output: "mc/two_k${steps}_given.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: mc_two_detect
    command: recon-mc
    matrix: {steps: "${two_steps}"}
    inputs: {projections: "acq/two_k${steps}.nii.gz", motion: "motion/two_k${steps}_detect_schedule.json",
             mu: phantom/mu.nii.gz}
    outputs: {output: "mc/two_k${steps}_detect.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: report
    python: gcomreg.studies.patient_motion:report
    inputs:
      object: phantom/heart.nii.gz
      activity: phantom/activity.nii.gz
      labels: phantom/labels.nii.gz
      one_tracker: "${acq_one.tracker-out}"
      two_tracker: "${acq_two.tracker-out}"
      one_given: "${est_one_given.output}"
      one_detect: "${est_one_detect.output}"
      two_given: "${est_two_given.output}"
      two_detect: "${est_two_detect.output}"
      static: "${est_static.output}"
      one_none: "${mc_one_none.output}"
      one_true: "${mc_one_true.output}"
      one_given_mc: "${mc_one_given.output}"
      one_detect_mc: "${mc_one_detect.output}"
      two_none: "${mc_two_none.output}"
      two_true: "${mc_two_true.output}"
      two_given_mc: "${mc_two_given.output}"
      two_detect_mc: "${mc_two_detect.output}"
    params: {size: "${size}", views: "${views}", rounds: "${rounds}", one_steps: "${one_steps}",
             two_steps: "${two_steps}"}
    outputs:
      report: report.md
      results: results.json
      slices: fig_slices.png
      polar: fig_polar.png
