schema: gcomreg-workflow/1
name: gated_ed_es
description: >
  Feng et al. (2006), sec. II.D / III.C: the end-diastolic (ED) and end-systolic (ES) frames of a
  gated MCAT-like heart (LV shortening and wall thickening: a non-rigid change); the ES frame moved
  by an exaggerated translation and 15 degrees about y; GCOM and principal-axes estimates of the
  rigid part; ES summed into ED with and without compensation (Fig. 6). Beyond the paper: the
  refinement, and the apparent motion the non-rigid change alone produces (ES not moved).

vars:
  size: 128
  views: 60
  arc: 180
  start: 225           # first gantry angle: a cardiac 180° arc from LPO 45° to RAO 45° (over the heart)
  iterations: 6
  subsets: 10
  counts: 1M          # counts from the heart in each frame's acquisition
  seed: 2006

profiles:
  full: {}
  quick: {size: 64, iterations: 4}
  tiny: {size: 32, views: 24, iterations: 2, subsets: 4}

steps:
  - id: phantom_ed
    description: end-diastole, the reference
    command: simulate phantom
    outputs: {output: phantom/ed}
    args: {name: gated, size: "${size}", state: ed, quiet: true}

  - id: phantom_es
    description: end-systole moved by the paper's exaggerated rigid motion (position 2)
    command: simulate phantom
    outputs: {output: phantom/es}
    args: {name: gated, size: "${size}", state: es, position: 2, quiet: true}

  - id: phantom_es0
    description: end-systole not moved (the non-rigid change alone)
    command: simulate phantom
    outputs: {output: phantom/es0}
    args: {name: gated, size: "${size}", state: es, quiet: true}

  - id: project
    command: simulate project
    matrix: {frame: [ed, es, es0]}
    inputs:
      activity: "phantom/${frame}/activity.nii.gz"
      mu: "phantom/${frame}/mu.nii.gz"
      heart: "phantom/${frame}/heart.nii.gz"
    outputs: {output: "proj/${frame}.nii.gz"}
    args: {views: "${views}", arc-deg: "${arc}", start-deg: "${start}", counts-heart: "${counts}", seed: "${seed}-${frame}", quiet: true}

  - id: recon
    command: reconstruct
    matrix: {frame: [ed, es, es0]}
    inputs: {projections: "proj/${frame}.nii.gz", mu: "phantom/${frame}/mu.nii.gz"}
    outputs: {output: "recon/${frame}.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: estimate
    command: estimate
    matrix: {moving: [es, es0], method: [gcom, pa]}
    inputs: {reference: recon/ed.nii.gz, moving: ["recon/${moving}.nii.gz"]}
    outputs: {output: "motion/${moving}_${method}.json"}
    args: {method: "${method}", quiet: true}

  - id: estimate_refine
    command: estimate
    matrix: {moving: [es, es0]}
    inputs: {reference: recon/ed.nii.gz, moving: ["recon/${moving}.nii.gz"]}
    outputs: {output: "motion/${moving}_refine.json"}
    args: {method: gcom, refine: true, quiet: true}

  - id: sum
    description: ES moved back and summed into ED (Fig. 6)
    command: sum
    matrix: {motion: [gcom, pa, refine]}
    inputs: {frames: [recon/ed.nii.gz, recon/es.nii.gz], motion: "motion/es_${motion}.json"}
    outputs: {output: "sum/${motion}.nii.gz"}
    args: {quiet: true}

  - id: sum_true
    command: sum
    inputs: {frames: [recon/ed.nii.gz, recon/es.nii.gz], motion: phantom/es/motion.json}
    outputs: {output: sum/true.nii.gz}
    args: {quiet: true}

  - id: sum_none
    command: sum
    inputs: {frames: [recon/ed.nii.gz, recon/es.nii.gz]}
    outputs: {output: sum/none.nii.gz}
    args: {no-compensation: true, quiet: true}

  - id: report
    python: gcomreg.studies.gated:report
    inputs:
      truth: phantom/es/motion.json
      object: phantom/ed/activity.nii.gz
      ed: recon/ed.nii.gz
      es: recon/es.nii.gz
      estimates: "${estimate.output}"
      refined: "${estimate_refine.output}"
      sums: "${sum.output}"
      sum_true: sum/true.nii.gz
      sum_none: sum/none.nii.gz
    params: {size: "${size}", views: "${views}", iterations: "${iterations}"}
    outputs: {report: report.md, results: results.json, fig6: fig6_gated.png}
