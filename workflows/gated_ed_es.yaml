schema: gcomreg-workflow/1
name: gated_ed_es
description: >
  Feng et al. (2006), sec. II.D / III.C: the end-diastolic (ED) and end-systolic (ES) frames of a
  gated MCAT-like heart (LV shortening and wall thickening: a non-rigid change); the ES frame moved
  by an exaggerated translation and 15 degrees about y; GCOM and principal-axes estimates of the
  rigid part; ES summed into ED with and without compensation (Fig. 6). Beyond the paper: the
  refinement, and the apparent motion the non-rigid change alone produces (ES not moved). Every
  acquisition is repeated `replicates` times with its own Poisson seeds, drawn on noise-free
  projections computed once; the report gives mean ± SD and min-max over the replicates and paired
  comparisons of the methods.
  Simulated with a forward model independent of the reconstruction's (`oversample`, default 2): the
  analytic phantom evaluated on a 2x finer grid and projected by the ray-driven projector;
  `--set oversample=1` simulates with the reconstruction's own projector and grid.

vars:
  size: 128
  views: 60
  arc: 180
  start: 225           # first gantry angle: a cardiac 180° arc from LPO 45° to RAO 45° (over the heart)
  iterations: 6
  subsets: 10
  counts: 1M          # counts from the heart in each frame's acquisition
  replicates: 20      # noise replicates (replicate r: seeds "${seed}-r<r>-<frame>")
  seed: 2006
  oversample: 2       # forward model of the simulation: the analytic phantom evaluated on a K-times finer grid
                      # and projected by the ray-driven projector (simulate --grid-oversample K); 1 = the
                      # reconstruction's own projector and grid (the "inverse crime"; docs/studies.md)

profiles:
  full: {}
  quick: {size: 64, iterations: 4, replicates: 5}
  tiny: {size: 32, views: 24, iterations: 2, subsets: 4, replicates: 2}

steps:
  - id: phantom_ed
    description: end-diastole, the reference
    command: simulate phantom
    outputs: {output: phantom/ed}
    args: {name: gated, size: "${size}", cardiac-phase: ed, quiet: true}

  - id: phantom_es
    description: end-systole moved by the paper's exaggerated rigid motion (position 2)
    command: simulate phantom
    outputs: {output: phantom/es}
    args: {name: gated, size: "${size}", cardiac-phase: es, position: 2, quiet: true}

  - id: phantom_es0
    description: end-systole not moved (the non-rigid change alone)
    command: simulate phantom
    outputs: {output: phantom/es0}
    args: {name: gated, size: "${size}", cardiac-phase: es, quiet: true}

  # Noise-free projections of each frame (once): the analytic phantom evaluated on the simulation grid
  # (K-times finer with oversample K), not the phantom steps' voxels; proj/nf/<frame>.nii.gz
  - id: project_nf_ed
    description: noise-free projections of end-diastole (once)
    command: simulate acquisition
    outputs: {output: proj/nf/ed.nii.gz, schedule-out: proj/nf/ed_schedule.json, tracker-out: proj/nf/ed_tracker.json}
    args: &project_nf {name: gated, size: "${size}", cardiac-phase: ed, position: 1, views: "${views}", arc-deg: "${arc}",
                       start-deg: "${start}", counts-heart: "${counts}", noise-free: true, grid-oversample: "${oversample}",
                       quiet: true}

  - id: project_nf_es
    description: noise-free projections of end-systole moved by the rigid motion (once)
    command: simulate acquisition
    outputs: {output: proj/nf/es.nii.gz, schedule-out: proj/nf/es_schedule.json, tracker-out: proj/nf/es_tracker.json}
    args: {<<: *project_nf, cardiac-phase: es, position: 2}

  - id: project_nf_es0
    description: noise-free projections of end-systole not moved (once)
    command: simulate acquisition
    outputs: {output: proj/nf/es0.nii.gz, schedule-out: proj/nf/es0_schedule.json,
              tracker-out: proj/nf/es0_tracker.json}
    args: {<<: *project_nf, cardiac-phase: es, position: 1}

  - id: project
    description: Poisson noise per replicate on the noise-free projections
    command: simulate noise
    matrix: {replicate: "${replicates}", frame: [ed, es, es0]}
    inputs: {projections: "proj/nf/${frame}.nii.gz"}
    outputs: {output: "proj/r${replicate}/${frame}.nii.gz"}
    args: {seed: "${seed}-r${replicate}-${frame}", quiet: true}

  - id: recon
    command: reconstruct
    matrix: {replicate: "${replicates}", frame: [ed, es, es0]}
    inputs: {projections: "proj/r${replicate}/${frame}.nii.gz", mu: "phantom/${frame}/mu.nii.gz"}
    outputs: {output: "recon/r${replicate}/${frame}.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: estimate
    command: estimate
    matrix: {replicate: "${replicates}", moving: [es, es0], method: [gcom, pa]}
    inputs: {reference: "recon/r${replicate}/ed.nii.gz", moving: ["recon/r${replicate}/${moving}.nii.gz"]}
    outputs: {output: "motion/r${replicate}/${moving}_${method}.json"}
    args: {method: "${method}", quiet: true}

  - id: estimate_refine
    command: estimate
    matrix: {replicate: "${replicates}", moving: [es, es0]}
    inputs: {reference: "recon/r${replicate}/ed.nii.gz", moving: ["recon/r${replicate}/${moving}.nii.gz"]}
    outputs: {output: "motion/r${replicate}/${moving}_refine.json"}
    args: {method: gcom, refine: true, quiet: true}

  - id: sum
    description: ES moved back and summed into ED (Fig. 6)
    command: sum
    matrix: {replicate: "${replicates}", motion: [gcom, pa, refine]}
    inputs: {frames: ["recon/r${replicate}/ed.nii.gz", "recon/r${replicate}/es.nii.gz"],
             motion: "motion/r${replicate}/es_${motion}.json"}
    outputs: {output: "sum/r${replicate}/${motion}.nii.gz"}
    args: {quiet: true}

  - id: sum_true
    command: sum
    matrix: {replicate: "${replicates}"}
    inputs: {frames: ["recon/r${replicate}/ed.nii.gz", "recon/r${replicate}/es.nii.gz"], motion: phantom/es/motion.json}
    outputs: {output: "sum/r${replicate}/true.nii.gz"}
    args: {quiet: true}

  - id: sum_none
    command: sum
    matrix: {replicate: "${replicates}"}
    inputs: {frames: ["recon/r${replicate}/ed.nii.gz", "recon/r${replicate}/es.nii.gz"]}
    outputs: {output: "sum/r${replicate}/none.nii.gz"}
    args: {no-compensation: true, quiet: true}

  - id: report
    python: gcomreg.studies.gated:report
    inputs:
      truth: phantom/es/motion.json
      object: phantom/ed/activity.nii.gz
      recon: "${recon.output}"
      estimates: "${estimate.output}"
      refined: "${estimate_refine.output}"
      sums: "${sum.output}"
      sum_true: "${sum_true.output}"
      sum_none: "${sum_none.output}"
    params: {size: "${size}", views: "${views}", iterations: "${iterations}", replicates: "${replicates}",
             seed: "${seed}", oversample: "${oversample}"}
    outputs: {report: report.md, results: results.json, fig6: fig6_gated.png}
