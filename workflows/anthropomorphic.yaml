schema: gcomreg-workflow/1
name: anthropomorphic
description: >
  Feng et al. (2006), sec. II.C / III.B: the Data Spectrum-like torso phantom with cardiac insert
  acquired separately in four positions (two heads, 34 steps each, 204 degrees in all, with
  scatter windows), each reconstructed by OSEM (6 iterations) with attenuation (its own mu-map),
  resolution recovery and TEW scatter correction; the motions of positions 2-4 from position 1
  estimated by GCOM points and principal axes (and gcomreg's refinement) and compared with a
  simulated Polaris tracker and the exact motion (Table IV); the four reconstructions summed with
  and without compensation (Fig. 3); the periodic motion-present acquisition reconstructed with
  the tracker motion, without compensation and with the GCOM motion (Fig. 4) and their LV polar
  maps (Fig. 5). Every acquisition (and the tracker's measurement error) is repeated `replicates`
  times with its own seeds; the phantoms and the noise-free projections are computed once and
  shared. The report gives mean ± SD and min-max over the replicates, paired comparisons and the
  paper's claims tested.
  Simulated with a forward model independent of the reconstruction's (`oversample`, default 2): the
  analytic phantom evaluated on a 2x finer grid and projected by the ray-driven projector;
  `--set oversample=1` simulates with the reconstruction's own projector and grid.

vars:
  size: 128            # grid N^3 (400 mm field of view); detector N x N bins
  views: 34            # steps per head (the paper: 34 steps of 3 degrees, 102 degrees per head)
  arc: 102             # degrees per head; two heads on adjacent arcs: 204 degrees in all
  heads: 2
  # Gantry angle of the first view (0 = detector anterior, 90 = the patient's right): from 213
  # the 204 degrees run from left posterior oblique through left lateral and anterior to 57
  # (right anterior oblique), centred on LAO 45 as cardiac orbits are. From 0 they would pass
  # over the patient's right and back, and the LV wall comes out far from uniform (noise-free,
  # 64³, 6 iterations: polar-map segments with a 19 % coefficient of variation, against 5.5 %
  # with this orbit; docs/studies.md).
  start: 213
  iterations: 6        # the paper: six OSEM iterations
  # Subsets interleave the views (subset m: views m, m+S, ...) and the mixed acquisition is in
  # position (step mod 4) at time step `step`: S a multiple of 4 gives each subset one position,
  # S = 2 mod 4 (the default 10) two, and each subset then pulls the uncompensated image towards
  # its own positions (at 64³, about 40 subset updates: 0.36 relative RMSD from a 60-iteration
  # MLEM of the same data with S = 5 or 7, 1.0-1.1 with S = 10 or 14, 1.4-1.6 with S = 4 or 8).
  # An odd S of at most 8 (34 steps per head) puts every position in every subset.
  subsets: 7
  counts: 1M           # expected primary counts from the heart wall per acquisition
  jitter: [0.1, 0.1]   # tracker measurement error: SD of rotation (deg) and translation (mm)
  replicates: 20       # noise replicates (replicate r: Poisson and tracker seeds "${seed}-r<r>-...")
  seed: 2006
  oversample: 2        # forward model of the simulation: the analytic phantom evaluated on a K-times finer grid
                       # and projected by the ray-driven projector (simulate --grid-oversample K); 1 = the
                       # reconstruction's own projector and grid (the "inverse crime"; docs/studies.md)

profiles:
  full: {}
  quick: {size: 64, replicates: 5}                       # 25-60 s per replicate on 2 cores (--jobs 2), by load
  tiny: {size: 32, iterations: 2, replicates: 2}         # the test suite's run

steps:
  # ---- shared by every replicate: phantoms, noise-free projections, exact motions ----
  - id: phantom
    description: the torso in the paper's four positions (position 1 is the baseline)
    command: simulate phantom
    matrix: {position: [1, 2, 3, 4]}
    outputs: {output: "phantom/pos${position}"}
    args: {name: anthropomorphic, size: "${size}", position: "${position}", quiet: true}

  - id: project_nf
    description: >
      one motion-free acquisition per position, with lower and upper scatter windows (noise-free, once): the
      analytic phantom evaluated on the simulation grid (K-times finer with oversample K), not the phantom
      step's voxels
    command: simulate acquisition
    matrix: {position: [1, 2, 3, 4]}
    outputs:
      output: "proj/nf/pos${position}.nii.gz"
      schedule-out: "proj/nf/pos${position}_schedule.json"
      tracker-out: "proj/nf/pos${position}_tracker.json"
    args: {name: anthropomorphic, size: "${size}", position: "${position}", views: "${views}", arc-deg: "${arc}",
           heads: "${heads}", start-deg: "${start}", counts-heart: "${counts}", noise-free: true, scatter-model: true,
           upper-window: true, grid-oversample: "${oversample}", quiet: true}

  - id: exact_motion
    description: the exact motions of positions 2-4 from position 1, as one motion file
    python: gcomreg.studies.anthropomorphic:exact_motion
    inputs:
      truths: [phantom/pos1/motion.json, phantom/pos2/motion.json, phantom/pos3/motion.json,
               phantom/pos4/motion.json]
    outputs: {motion: motion/exact.json}

  - id: mixed_nf
    description: >
      the motion-present acquisition (noise-free, once): a new position at every time step
      (periodic schedule); its schedule and the exact tracker poses
    command: simulate acquisition
    outputs:
      output: mixed/nf.nii.gz
      schedule-out: mixed/schedule.json
      tracker-out: mixed/nf_tracker.json
    args: {name: anthropomorphic, size: "${size}", views: "${views}", arc-deg: "${arc}", heads: "${heads}",
           start-deg: "${start}", schedule-kind: periodic, counts-heart: "${counts}", noise-free: true,
           scatter-model: true, upper-window: true, grid-oversample: "${oversample}", quiet: true}

  # ---- per replicate ----
  - id: project
    description: Poisson noise on the noise-free acquisition of each position (all windows)
    command: simulate noise
    matrix: {replicate: "${replicates}", position: [1, 2, 3, 4]}
    inputs: {projections: "proj/nf/pos${position}.nii.gz"}
    outputs: {output: "proj/r${replicate}/pos${position}.nii.gz"}
    args: {seed: "${seed}-r${replicate}-pos${position}", quiet: true}

  - id: recon
    description: OSEM with attenuation (the position's own mu-map), resolution recovery and TEW
    command: reconstruct
    matrix: {replicate: "${replicates}", position: [1, 2, 3, 4]}
    inputs: {projections: "proj/r${replicate}/pos${position}.nii.gz", mu: "phantom/pos${position}/mu.nii.gz"}
    outputs: {output: "recon/r${replicate}/pos${position}.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", scatter-correction: tew, quiet: true}

  - id: estimate
    description: positions 2-4 against the baseline, one frame each (Table IV)
    command: estimate
    matrix: {replicate: "${replicates}", method: [gcom, pa]}
    inputs:
      reference: "recon/r${replicate}/pos1.nii.gz"
      moving: ["recon/r${replicate}/pos2.nii.gz", "recon/r${replicate}/pos3.nii.gz", "recon/r${replicate}/pos4.nii.gz"]
    outputs: {output: "motion/r${replicate}/${method}.json"}
    args: {method: "${method}", quiet: true}

  - id: estimate_refine
    description: beyond the paper - GCOM followed by the intensity refinement
    command: estimate
    matrix: {replicate: "${replicates}"}
    inputs:
      reference: "recon/r${replicate}/pos1.nii.gz"
      moving: ["recon/r${replicate}/pos2.nii.gz", "recon/r${replicate}/pos3.nii.gz", "recon/r${replicate}/pos4.nii.gz"]
    outputs: {output: "motion/r${replicate}/refine.json"}
    args: {method: gcom, refine: true, quiet: true}

  - id: mixed
    description: the motion-present acquisition with Poisson noise
    command: simulate noise
    matrix: {replicate: "${replicates}"}
    inputs: {projections: mixed/nf.nii.gz}
    outputs: {output: "mixed/r${replicate}/mixed.nii.gz"}
    args: {seed: "${seed}-r${replicate}-mixed", quiet: true}

  - id: tracker
    description: a Polaris-like tracker measuring the four positions, its own error draw per replicate
    python: gcomreg.studies.anthropomorphic:tracker
    matrix: {replicate: "${replicates}"}
    inputs: {poses: mixed/nf_tracker.json}
    params: {jitter: "${jitter}", seed: "${seed}-r${replicate}-tracker"}
    outputs: {motion: "mixed/r${replicate}/tracker.json"}

  - id: sum
    description: the four reconstructions moved back onto position 1 and summed (Fig. 3)
    command: sum
    matrix: {replicate: "${replicates}", motion: [gcom, pa, refine]}
    inputs:
      frames: ["recon/r${replicate}/pos1.nii.gz", "recon/r${replicate}/pos2.nii.gz", "recon/r${replicate}/pos3.nii.gz",
               "recon/r${replicate}/pos4.nii.gz"]
      motion: "motion/r${replicate}/${motion}.json"
    outputs: {output: "sum/r${replicate}/${motion}.nii.gz"}
    args: {quiet: true}

  - id: sum_exact
    command: sum
    matrix: {replicate: "${replicates}"}
    inputs:
      frames: ["recon/r${replicate}/pos1.nii.gz", "recon/r${replicate}/pos2.nii.gz", "recon/r${replicate}/pos3.nii.gz",
               "recon/r${replicate}/pos4.nii.gz"]
      motion: motion/exact.json
    outputs: {output: "sum/r${replicate}/exact.nii.gz"}
    args: {quiet: true}

  - id: sum_tracker
    command: sum
    matrix: {replicate: "${replicates}"}
    inputs:
      frames: ["recon/r${replicate}/pos1.nii.gz", "recon/r${replicate}/pos2.nii.gz", "recon/r${replicate}/pos3.nii.gz",
               "recon/r${replicate}/pos4.nii.gz"]
      motion: "mixed/r${replicate}/tracker.json"
    outputs: {output: "sum/r${replicate}/tracker.nii.gz"}
    args: {quiet: true}

  - id: sum_none
    command: sum
    matrix: {replicate: "${replicates}"}
    inputs:
      frames: ["recon/r${replicate}/pos1.nii.gz", "recon/r${replicate}/pos2.nii.gz", "recon/r${replicate}/pos3.nii.gz",
               "recon/r${replicate}/pos4.nii.gz"]
    outputs: {output: "sum/r${replicate}/none.nii.gz"}
    args: {no-compensation: true, quiet: true}

  - id: mc_tracker
    description: the mixed data, OSEM modelling the tracker's motion (the truth of Fig. 4)
    command: recon-mc
    matrix: {replicate: "${replicates}"}
    inputs: {projections: "mixed/r${replicate}/mixed.nii.gz", schedule: mixed/schedule.json,
             states-from: "mixed/r${replicate}/tracker.json", mu: phantom/pos1/mu.nii.gz}
    outputs: {output: "mc/r${replicate}/tracker.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", scatter-correction: tew, quiet: true}

  - id: mc_exact
    description: beyond the paper - modelling the exact motion (the schedule's own states)
    command: recon-mc
    matrix: {replicate: "${replicates}"}
    inputs: {projections: "mixed/r${replicate}/mixed.nii.gz", schedule: mixed/schedule.json, mu: phantom/pos1/mu.nii.gz}
    outputs: {output: "mc/r${replicate}/exact.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", scatter-correction: tew, quiet: true}

  - id: mc_none
    description: the mixed data reconstructed without motion compensation
    command: reconstruct
    matrix: {replicate: "${replicates}"}
    inputs: {projections: "mixed/r${replicate}/mixed.nii.gz", mu: phantom/pos1/mu.nii.gz}
    outputs: {output: "mc/r${replicate}/none.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", scatter-correction: tew, quiet: true}

  - id: mc_est
    description: OSEM modelling the estimated motion (GCOM; GCOM + refinement beyond the paper)
    command: recon-mc
    matrix: {replicate: "${replicates}", motion: [gcom, refine]}
    inputs: {projections: "mixed/r${replicate}/mixed.nii.gz", schedule: mixed/schedule.json,
             states-from: "motion/r${replicate}/${motion}.json", mu: phantom/pos1/mu.nii.gz}
    outputs: {output: "mc/r${replicate}/${motion}.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", scatter-correction: tew, quiet: true}

  # ---- the mu dimension (beyond the paper): one mu-map (position 1's, one CT) for every position ----
  - id: recon_refmu
    description: positions 2-4 reconstructed with position 1's mu-map (the clinic, no realignment)
    command: reconstruct
    matrix: {replicate: "${replicates}", position: [2, 3, 4]}
    inputs: {projections: "proj/r${replicate}/pos${position}.nii.gz", mu: phantom/pos1/mu.nii.gz}
    outputs: {output: "recon/r${replicate}/pos${position}_refmu.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", scatter-correction: tew, quiet: true}

  - id: estimate_refmu
    command: estimate
    matrix: {replicate: "${replicates}", method: [gcom, pa]}
    inputs:
      reference: "recon/r${replicate}/pos1.nii.gz"
      moving: ["recon/r${replicate}/pos2_refmu.nii.gz", "recon/r${replicate}/pos3_refmu.nii.gz", "recon/r${replicate}/pos4_refmu.nii.gz"]
    outputs: {output: "motion/r${replicate}/refmu_${method}.json"}
    args: {method: "${method}", quiet: true}

  - id: estimate_refine_refmu
    command: estimate
    matrix: {replicate: "${replicates}"}
    inputs:
      reference: "recon/r${replicate}/pos1.nii.gz"
      moving: ["recon/r${replicate}/pos2_refmu.nii.gz", "recon/r${replicate}/pos3_refmu.nii.gz", "recon/r${replicate}/pos4_refmu.nii.gz"]
    outputs: {output: "motion/r${replicate}/refmu_refine.json"}
    args: {method: gcom, refine: true, quiet: true}

  - id: realign_pa
    description: gcomreg realign with principal axes (position 1's mu-map moved into each position, rounds)
    command: realign
    matrix: {replicate: "${replicates}"}
    inputs:
      reference: "proj/r${replicate}/pos1.nii.gz"
      moving: ["proj/r${replicate}/pos2.nii.gz", "proj/r${replicate}/pos3.nii.gz", "proj/r${replicate}/pos4.nii.gz"]
      mu: phantom/pos1/mu.nii.gz
    outputs: {output: "motion/r${replicate}/realigned_pa.json"}
    args: {method: pa, refine: false, iterations: "${iterations}", subsets: "${subsets}", scatter-correction: tew, quiet: true}

  - id: realign_refine
    description: gcomreg realign with GCOM + refine (GCOM alone diverges in the loop, docs/methods.md)
    command: realign
    matrix: {replicate: "${replicates}"}
    inputs:
      reference: "proj/r${replicate}/pos1.nii.gz"
      moving: ["proj/r${replicate}/pos2.nii.gz", "proj/r${replicate}/pos3.nii.gz", "proj/r${replicate}/pos4.nii.gz"]
      mu: phantom/pos1/mu.nii.gz
    outputs: {output: "motion/r${replicate}/realigned_refine.json"}
    args: {method: gcom, refine: true, iterations: "${iterations}", subsets: "${subsets}", scatter-correction: tew, quiet: true}

  - id: report
    python: gcomreg.studies.anthropomorphic:report
    inputs:
      exact: motion/exact.json
      trackers: "${tracker.motion}"
      object: phantom/pos1/activity.nii.gz
      labels: phantom/pos1/labels.nii.gz
      estimates: "${estimate.output}"
      refined: "${estimate_refine.output}"
      recon: "${recon.output}"
      sums: "${sum.output}"
      sum_exact: "${sum_exact.output}"
      sum_none: "${sum_none.output}"
      sum_tracker: "${sum_tracker.output}"
      mc_tracker: "${mc_tracker.output}"
      mc_exact: "${mc_exact.output}"
      mc_none: "${mc_none.output}"
      mc_est: "${mc_est.output}"
      mu_reference: "${estimate_refmu.output}"
      mu_reference_refine: "${estimate_refine_refmu.output}"
      mu_realigned_pa: "${realign_pa.output}"
      mu_realigned_refine: "${realign_refine.output}"
    params: {size: "${size}", views: "${views}", arc: "${arc}", heads: "${heads}", start: "${start}",
             iterations: "${iterations}", subsets: "${subsets}", counts: "${counts}", replicates: "${replicates}",
             seed: "${seed}", jitter: "${jitter}", oversample: "${oversample}"}
    outputs:
      report: report.md
      results: results.json
      fig3: fig3_sums.png
      fig4: fig4_mc.png
      fig5: fig5_polar.png
      fig_cardiac: fig_cardiac.png
