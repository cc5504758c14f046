schema: gcomreg-workflow/1
name: mcat_noise
description: >
  Feng et al. (2006), sec. II.B / III.A: the MCAT phantom (sources in heart and liver) in two
  configurations, 15 degrees about the vertical y axis plus a translation; noise-free, 1M, 0.5M
  and 0.1M counts in the heart; OSEM with attenuation and resolution compensation; GCOM and
  principal-axes estimates (and gcomreg's refinement); compensated and uncompensated sums (Fig. 1);
  a mixed two-state acquisition reconstructed with no compensation, the true motion and the GCOM
  motion (Fig. 2, Table III); Tables I and II.

vars:
  size: 128            # grid N^3 (400 mm field of view); detector N x N bins
  views: 60            # one head, 60 views over 180 degrees (the paper)
  arc: 180
  start: 225           # first gantry angle: a cardiac 180° arc from LPO 45° to RAO 45° (over the heart)
  iterations: 6
  subsets: 10
  noisy: [1M, 0.5M, 0.1M]      # counts in the heart (Poisson noise)
  levels: [nf, 1M, 0.5M, 0.1M]  # nf: noise-free (expected counts of 1M)
  seed: 2006

profiles:
  full: {}
  quick: {size: 64, iterations: 4}                       # about 2 minutes on 2 cores
  tiny: {size: 32, views: 24, iterations: 2, subsets: 4}  # the test suite's smoke run

steps:
  - id: phantom
    description: the MCAT torso in configuration 1 (reference) and 2 (the paper's moved pose)
    command: simulate phantom
    matrix: {config: [1, 2]}
    outputs: {output: "phantom/config${config}"}
    args: {name: mcat, size: "${size}", position: "${config}", quiet: true}

  - id: project_nf
    command: simulate project
    matrix: {config: [1, 2]}
    inputs:
      activity: "phantom/config${config}/activity.nii.gz"
      mu: "phantom/config${config}/mu.nii.gz"
      heart: "phantom/config${config}/heart.nii.gz"
    outputs: {output: "proj/nf/config${config}.nii.gz"}
    args: {views: "${views}", arc-deg: "${arc}", start-deg: "${start}", counts-heart: 1M, noise-free: true, quiet: true}

  - id: project
    command: simulate project
    matrix: {noise: "${noisy}", config: [1, 2]}
    inputs:
      activity: "phantom/config${config}/activity.nii.gz"
      mu: "phantom/config${config}/mu.nii.gz"
      heart: "phantom/config${config}/heart.nii.gz"
    outputs: {output: "proj/${noise}/config${config}.nii.gz"}
    args: {views: "${views}", arc-deg: "${arc}", start-deg: "${start}", counts-heart: "${noise}", seed: "${seed}-${noise}-config${config}",
           quiet: true}

  - id: recon
    description: OSEM with attenuation (the configuration's own mu-map) and resolution recovery
    command: reconstruct
    matrix: {noise: "${levels}", config: [1, 2]}
    inputs: {projections: "proj/${noise}/config${config}.nii.gz", mu: "phantom/config${config}/mu.nii.gz"}
    outputs: {output: "recon/${noise}/config${config}.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: estimate
    command: estimate
    matrix: {noise: "${levels}", method: [gcom, pa]}
    inputs: {reference: "recon/${noise}/config1.nii.gz", moving: ["recon/${noise}/config2.nii.gz"]}
    outputs: {output: "motion/${noise}/${method}.json"}
    args: {method: "${method}", quiet: true}

  - id: estimate_refine
    description: beyond the paper - GCOM followed by the intensity refinement
    command: estimate
    matrix: {noise: "${levels}"}
    inputs: {reference: "recon/${noise}/config1.nii.gz", moving: ["recon/${noise}/config2.nii.gz"]}
    outputs: {output: "motion/${noise}/refine.json"}
    args: {method: gcom, refine: true, quiet: true}

  - id: sum
    description: the configuration-2 image moved back and summed into configuration 1 (Fig. 1)
    command: sum
    matrix: {noise: "${levels}", motion: [gcom, refine]}
    inputs:
      frames: ["recon/${noise}/config1.nii.gz", "recon/${noise}/config2.nii.gz"]
      motion: "motion/${noise}/${motion}.json"
    outputs: {output: "sum/${noise}/${motion}.nii.gz"}
    args: {quiet: true}

  - id: sum_true
    command: sum
    matrix: {noise: "${levels}"}
    inputs:
      frames: ["recon/${noise}/config1.nii.gz", "recon/${noise}/config2.nii.gz"]
      motion: "phantom/config2/motion.json"
    outputs: {output: "sum/${noise}/true.nii.gz"}
    args: {quiet: true}

  - id: sum_none
    command: sum
    matrix: {noise: "${levels}"}
    inputs: {frames: ["recon/${noise}/config1.nii.gz", "recon/${noise}/config2.nii.gz"]}
    outputs: {output: "sum/${noise}/none.nii.gz"}
    args: {no-compensation: true, quiet: true}

  - id: mixed_nf
    description: the motion-present acquisition, back and forth between the configurations at every view
    command: simulate acquisition
    outputs:
      output: mixed/nf.nii.gz
      schedule-out: mixed/nf_schedule.json
      tracker-out: mixed/nf_tracker.json
    args: {name: mcat, size: "${size}", views: "${views}", arc-deg: "${arc}", start-deg: "${start}", schedule: alternating,
           counts-heart: 1M, noise-free: true, quiet: true}

  - id: mixed
    command: simulate acquisition
    matrix: {noise: "${noisy}"}
    outputs:
      output: "mixed/${noise}.nii.gz"
      schedule-out: "mixed/${noise}_schedule.json"
      tracker-out: "mixed/${noise}_tracker.json"
    args: {name: mcat, size: "${size}", views: "${views}", arc-deg: "${arc}", start-deg: "${start}", schedule: alternating,
           counts-heart: "${noise}", seed: "${seed}-${noise}-mixed", quiet: true}

  - id: mc_none
    description: the mixed data reconstructed without motion compensation
    command: reconstruct
    matrix: {noise: "${levels}"}
    inputs: {projections: "mixed/${noise}.nii.gz", mu: phantom/config1/mu.nii.gz}
    outputs: {output: "mc/${noise}/none.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: mc_true
    description: OSEM modelling the true motion at every view (the truth of Table III)
    command: recon-mc
    matrix: {noise: "${levels}"}
    inputs: {projections: "mixed/${noise}.nii.gz", motion: "mixed/${noise}_schedule.json",
             mu: phantom/config1/mu.nii.gz}
    outputs: {output: "mc/${noise}/true.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: mc_est
    description: OSEM modelling the estimated motion (GCOM, and GCOM + refinement)
    command: recon-mc
    matrix: {noise: "${levels}", motion: [gcom, refine]}
    inputs: {projections: "mixed/${noise}.nii.gz", motion: "mixed/${noise}_schedule.json",
             states-from: "motion/${noise}/${motion}.json", mu: phantom/config1/mu.nii.gz}
    outputs: {output: "mc/${noise}/${motion}.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: report
    python: gcomreg.studies.mcat:report
    inputs:
      truth: phantom/config2/motion.json
      object: phantom/config1/activity.nii.gz
      estimates: "${estimate.output}"
      refined: "${estimate_refine.output}"
      recon: "${recon.output}"
      sums: "${sum.output}"
      sums_true: "${sum_true.output}"
      sums_none: "${sum_none.output}"
      mc_none: "${mc_none.output}"
      mc_true: "${mc_true.output}"
      mc_est: "${mc_est.output}"
    params: {levels: "${levels}", size: "${size}", views: "${views}", iterations: "${iterations}"}
    outputs:
      report: report.md
      results: results.json
      fig1: fig1_sums.png
      fig2: fig2_mc.png
