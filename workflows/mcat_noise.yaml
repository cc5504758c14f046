schema: gcomreg-workflow/1
name: mcat_noise
description: >
  Feng et al. (2006), sec. II.B / III.A: the MCAT phantom (sources in heart and liver) in two
  configurations, 15 degrees about the vertical y axis plus a translation; noise-free, 1M, 0.5M
  and 0.1M counts in the heart; OSEM with attenuation and resolution compensation; GCOM and
  principal-axes estimates (and gcomreg's refinement); compensated and uncompensated sums (Fig. 1);
  a mixed two-state acquisition reconstructed with no compensation, the true motion and the GCOM
  motion (Fig. 2, Table III); Tables I and II. Every noisy case is repeated `replicates` times, each
  replicate with its own Poisson seeds; what does not depend on the noise (the phantoms, the
  noise-free projections, the noise-free case itself) is computed once and shared. The report gives
  mean ± SD and min-max over the replicates, paired comparisons of the methods (Wilcoxon signed-rank)
  and tests the paper's claims (Hodges-Lehmann intervals, Holm across the claims, a verdict rule stated
  in the report). Beyond the paper: one mu-map for both poses (`mu_noise`), and the field of view
  (`fov_noise`): the camera's axial field of view (`axial_fov_mm`, 150 mm) cuts the torso, the body
  continuing beyond the cut, estimated by GCOM, principal axes and GCOM + refine beside the whole case.
  Simulated with a forward model independent of the reconstruction's (`oversample`, default 2): the
  analytic phantom evaluated on a 2x finer grid and projected by the ray-driven projector;
  `--set oversample=1` simulates with the reconstruction's own projector and grid.

vars:
  size: 128            # grid N^3 (400 mm field of view); detector N x N bins
  views: 60            # one head, 60 views over 180 degrees (the paper)
  arc: 180
  start: 225           # first gantry angle: a cardiac 180° arc from LPO 45° to RAO 45° (over the heart)
  iterations: 6
  subsets: 10
  noisy: [1M, 0.5M, 0.1M]      # counts in the heart (Poisson noise); the noise-free case (nf) always runs
  replicates: 20       # noise replicates per noisy case (replicate r: seeds "${seed}-r<r>-...")
  mu_noise: [1M]       # noise levels of the mu dimension: own / reference / realigned mu-map (issue 13)
  fov_noise: [1M]      # noise levels of the fov dimension (issue 22): whole / cut by the camera's axial field of view
  axial_fov_mm: 150    # the cut case's axial field of view (mm; the grid is 400 mm): the body continues beyond it
  seed: 2006
  oversample: 2        # forward model of the simulation: the analytic phantom evaluated on a K-times finer grid
                       # and projected by the ray-driven projector (simulate --grid-oversample K); 1 = the
                       # reconstruction's own projector and grid (the "inverse crime"; docs/studies.md)

profiles:
  full: {}
  quick: {size: 64, iterations: 4, replicates: 5}                       # about 4 min on 2 quiet cores (docs/studies.md)
  tiny: {size: 32, views: 24, iterations: 2, subsets: 4, replicates: 2}  # the test suite's smoke run

steps:
  # ---- shared by every replicate: phantoms, noise-free projections, the noise-free case ----
  - id: phantom
    description: the MCAT torso in configuration 1 (reference) and 2 (the paper's moved pose)
    command: simulate phantom
    matrix: {config: [1, 2]}
    outputs: {output: "phantom/config${config}"}
    args: {name: mcat, size: "${size}", position: "${config}", quiet: true}

  - id: project_nf
    description: >
      noise-free projections of each configuration (the expectation of 1M counts in the heart), projected
      once: the analytic phantom evaluated on the simulation grid (K-times finer with oversample K), not the
      phantom step's voxels
    command: simulate acquisition
    matrix: {config: [1, 2]}
    outputs:
      output: "proj/nf/config${config}.nii.gz"
      schedule-out: "proj/nf/config${config}_schedule.json"
      tracker-out: "proj/nf/config${config}_tracker.json"
    args: {name: mcat, size: "${size}", position: "${config}", views: "${views}", arc-deg: "${arc}",
           start-deg: "${start}", counts-heart: 1M, noise-free: true, grid-oversample: "${oversample}", quiet: true}

  - id: mixed_nf
    description: the motion-present acquisition, back and forth between the configurations at every view (noise-free)
    command: simulate acquisition
    outputs:
      output: mixed/nf.nii.gz
      schedule-out: mixed/nf_schedule.json
      tracker-out: mixed/nf_tracker.json
    args: {name: mcat, size: "${size}", views: "${views}", arc-deg: "${arc}", start-deg: "${start}", schedule-kind: alternating,
           counts-heart: 1M, noise-free: true, grid-oversample: "${oversample}", quiet: true}

  - id: recon_nf
    description: OSEM with attenuation (the configuration's own mu-map) and resolution recovery
    command: reconstruct
    matrix: {config: [1, 2]}
    inputs: {projections: "proj/nf/config${config}.nii.gz", mu: "phantom/config${config}/mu.nii.gz"}
    outputs: {output: "recon/nf/config${config}.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: estimate_nf
    command: estimate
    matrix: {method: [gcom, pa]}
    inputs: {reference: recon/nf/config1.nii.gz, moving: [recon/nf/config2.nii.gz]}
    outputs: {output: "motion/nf/${method}.json"}
    args: {method: "${method}", quiet: true}

  - id: estimate_refine_nf
    command: estimate
    inputs: {reference: recon/nf/config1.nii.gz, moving: [recon/nf/config2.nii.gz]}
    outputs: {output: motion/nf/refine.json}
    args: {method: gcom, refine: true, quiet: true}

  - id: sum_nf
    command: sum
    matrix: {motion: [gcom, refine]}
    inputs: {frames: [recon/nf/config1.nii.gz, recon/nf/config2.nii.gz], motion: "motion/nf/${motion}.json"}
    outputs: {output: "sum/nf/${motion}.nii.gz"}
    args: {quiet: true}

  - id: sum_true_nf
    command: sum
    inputs: {frames: [recon/nf/config1.nii.gz, recon/nf/config2.nii.gz], motion: phantom/config2/motion.json}
    outputs: {output: sum/nf/true.nii.gz}
    args: {quiet: true}

  - id: sum_none_nf
    command: sum
    inputs: {frames: [recon/nf/config1.nii.gz, recon/nf/config2.nii.gz]}
    outputs: {output: sum/nf/none.nii.gz}
    args: {no-compensation: true, quiet: true}

  - id: mc_none_nf
    command: reconstruct
    inputs: {projections: mixed/nf.nii.gz, mu: phantom/config1/mu.nii.gz}
    outputs: {output: mc/nf/none.nii.gz}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: mc_true_nf
    command: recon-mc
    inputs: {projections: mixed/nf.nii.gz, schedule: mixed/nf_schedule.json, mu: phantom/config1/mu.nii.gz}
    outputs: {output: mc/nf/true.nii.gz}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: mc_est_nf
    command: recon-mc
    matrix: {motion: [gcom, refine]}
    inputs: {projections: mixed/nf.nii.gz, schedule: mixed/nf_schedule.json, states-from: "motion/nf/${motion}.json",
             mu: phantom/config1/mu.nii.gz}
    outputs: {output: "mc/nf/${motion}.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  # ---- per replicate and noise level: Poisson draws on the shared noise-free projections ----
  - id: project
    description: Poisson noise at the case's counts on the noise-free projections (no second projection)
    command: simulate noise
    matrix: {replicate: "${replicates}", noise: "${noisy}", config: [1, 2]}
    inputs: {projections: "proj/nf/config${config}.nii.gz"}
    outputs: {output: "proj/r${replicate}/${noise}/config${config}.nii.gz"}
    args: {counts-heart: "${noise}", seed: "${seed}-r${replicate}-${noise}-config${config}", quiet: true}

  - id: recon
    command: reconstruct
    matrix: {replicate: "${replicates}", noise: "${noisy}", config: [1, 2]}
    inputs: {projections: "proj/r${replicate}/${noise}/config${config}.nii.gz", mu: "phantom/config${config}/mu.nii.gz"}
    outputs: {output: "recon/r${replicate}/${noise}/config${config}.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: estimate
    command: estimate
    matrix: {replicate: "${replicates}", noise: "${noisy}", method: [gcom, pa]}
    inputs: {reference: "recon/r${replicate}/${noise}/config1.nii.gz", moving: ["recon/r${replicate}/${noise}/config2.nii.gz"]}
    outputs: {output: "motion/r${replicate}/${noise}/${method}.json"}
    args: {method: "${method}", quiet: true}

  - id: estimate_refine
    description: beyond the paper - GCOM followed by the intensity refinement
    command: estimate
    matrix: {replicate: "${replicates}", noise: "${noisy}"}
    inputs: {reference: "recon/r${replicate}/${noise}/config1.nii.gz", moving: ["recon/r${replicate}/${noise}/config2.nii.gz"]}
    outputs: {output: "motion/r${replicate}/${noise}/refine.json"}
    args: {method: gcom, refine: true, quiet: true}

  - id: sum
    description: the configuration-2 image moved back and summed into configuration 1 (Fig. 1)
    command: sum
    matrix: {replicate: "${replicates}", noise: "${noisy}", motion: [gcom, refine]}
    inputs:
      frames: ["recon/r${replicate}/${noise}/config1.nii.gz", "recon/r${replicate}/${noise}/config2.nii.gz"]
      motion: "motion/r${replicate}/${noise}/${motion}.json"
    outputs: {output: "sum/r${replicate}/${noise}/${motion}.nii.gz"}
    args: {quiet: true}

  - id: sum_true
    command: sum
    matrix: {replicate: "${replicates}", noise: "${noisy}"}
    inputs:
      frames: ["recon/r${replicate}/${noise}/config1.nii.gz", "recon/r${replicate}/${noise}/config2.nii.gz"]
      motion: phantom/config2/motion.json
    outputs: {output: "sum/r${replicate}/${noise}/true.nii.gz"}
    args: {quiet: true}

  - id: sum_none
    command: sum
    matrix: {replicate: "${replicates}", noise: "${noisy}"}
    inputs: {frames: ["recon/r${replicate}/${noise}/config1.nii.gz", "recon/r${replicate}/${noise}/config2.nii.gz"]}
    outputs: {output: "sum/r${replicate}/${noise}/none.nii.gz"}
    args: {no-compensation: true, quiet: true}

  - id: mixed
    description: the mixed acquisition with Poisson noise (the noise-free one's schedule)
    command: simulate noise
    matrix: {replicate: "${replicates}", noise: "${noisy}"}
    inputs: {projections: mixed/nf.nii.gz}
    outputs: {output: "mixed/r${replicate}/${noise}.nii.gz"}
    args: {counts-heart: "${noise}", seed: "${seed}-r${replicate}-${noise}-mixed", quiet: true}

  - id: mc_none
    description: the mixed data reconstructed without motion compensation
    command: reconstruct
    matrix: {replicate: "${replicates}", noise: "${noisy}"}
    inputs: {projections: "mixed/r${replicate}/${noise}.nii.gz", mu: phantom/config1/mu.nii.gz}
    outputs: {output: "mc/r${replicate}/${noise}/none.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: mc_true
    description: OSEM modelling the true motion at every view (the truth of Table III)
    command: recon-mc
    matrix: {replicate: "${replicates}", noise: "${noisy}"}
    inputs: {projections: "mixed/r${replicate}/${noise}.nii.gz", schedule: mixed/nf_schedule.json,
             mu: phantom/config1/mu.nii.gz}
    outputs: {output: "mc/r${replicate}/${noise}/true.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: mc_est
    description: OSEM modelling the estimated motion (GCOM, and GCOM + refinement)
    command: recon-mc
    matrix: {replicate: "${replicates}", noise: "${noisy}", motion: [gcom, refine]}
    inputs: {projections: "mixed/r${replicate}/${noise}.nii.gz", schedule: mixed/nf_schedule.json,
             states-from: "motion/r${replicate}/${noise}/${motion}.json", mu: phantom/config1/mu.nii.gz}
    outputs: {output: "mc/r${replicate}/${noise}/${motion}.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  # ---- the mu dimension (beyond the paper): one mu-map (configuration 1's, one CT) for both poses ----
  - id: recon_refmu
    description: configuration 2 reconstructed with configuration 1's mu-map (the clinic, no realignment)
    command: reconstruct
    matrix: {replicate: "${replicates}", noise: "${mu_noise}"}
    inputs: {projections: "proj/r${replicate}/${noise}/config2.nii.gz", mu: phantom/config1/mu.nii.gz}
    outputs: {output: "recon/r${replicate}/${noise}/config2_refmu.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: estimate_refmu
    command: estimate
    matrix: {replicate: "${replicates}", noise: "${mu_noise}", method: [gcom, pa]}
    inputs: {reference: "recon/r${replicate}/${noise}/config1.nii.gz", moving: ["recon/r${replicate}/${noise}/config2_refmu.nii.gz"]}
    outputs: {output: "motion/r${replicate}/${noise}/refmu_${method}.json"}
    args: {method: "${method}", quiet: true}

  - id: estimate_refine_refmu
    command: estimate
    matrix: {replicate: "${replicates}", noise: "${mu_noise}"}
    inputs: {reference: "recon/r${replicate}/${noise}/config1.nii.gz", moving: ["recon/r${replicate}/${noise}/config2_refmu.nii.gz"]}
    outputs: {output: "motion/r${replicate}/${noise}/refmu_refine.json"}
    args: {method: gcom, refine: true, quiet: true}

  - id: realign_pa
    description: gcomreg realign with principal axes (configuration 1's mu-map moved into configuration 2's pose, rounds)
    command: realign
    matrix: {replicate: "${replicates}", noise: "${mu_noise}"}
    inputs: {reference: "proj/r${replicate}/${noise}/config1.nii.gz", moving: ["proj/r${replicate}/${noise}/config2.nii.gz"],
             mu: phantom/config1/mu.nii.gz}
    outputs: {output: "motion/r${replicate}/${noise}/realigned_pa.json"}
    args: {method: pa, refine: false, iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: realign_refine
    description: gcomreg realign with GCOM + refine (GCOM alone diverges in the loop, docs/methods.md)
    command: realign
    matrix: {replicate: "${replicates}", noise: "${mu_noise}"}
    inputs: {reference: "proj/r${replicate}/${noise}/config1.nii.gz", moving: ["proj/r${replicate}/${noise}/config2.nii.gz"],
             mu: phantom/config1/mu.nii.gz}
    outputs: {output: "motion/r${replicate}/${noise}/realigned_refine.json"}
    args: {method: gcom, refine: true, iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  # ---- the fov dimension (beyond the paper; issue 22): the camera's axial field of view cuts the body ----
  - id: phantom_cut
    description: >
      configurations 1 and 2 on the grid the cut field of view keeps (the central axial rows: the mu-maps of
      the cut reconstructions, and the truth; the body is the same, cut)
    command: simulate phantom
    matrix: {config: [1, 2]}
    outputs: {output: "phantom_cut/config${config}"}
    args: {name: mcat, size: "${size}", position: "${config}", axial-fov-mm: "${axial_fov_mm}", quiet: true}

  - id: project_nf_cut
    description: >
      noise-free projections with an axial field of view of axial_fov_mm: the body continues beyond it
      (its attenuation and its activity outside the field of view are simulated), the detector keeps the
      central rows; projected once, with the study's forward model
    command: simulate acquisition
    matrix: {config: [1, 2]}
    outputs:
      output: "proj/nf_cut/config${config}.nii.gz"
      schedule-out: "proj/nf_cut/config${config}_schedule.json"
      tracker-out: "proj/nf_cut/config${config}_tracker.json"
    args: {name: mcat, size: "${size}", position: "${config}", views: "${views}", arc-deg: "${arc}",
           start-deg: "${start}", counts-heart: 1M, noise-free: true, grid-oversample: "${oversample}",
           axial-fov-mm: "${axial_fov_mm}", quiet: true}

  - id: project_cut
    description: Poisson noise on the cut noise-free projections (its own seeds)
    command: simulate noise
    matrix: {replicate: "${replicates}", noise: "${fov_noise}", config: [1, 2]}
    inputs: {projections: "proj/nf_cut/config${config}.nii.gz"}
    outputs: {output: "proj/r${replicate}/${noise}_cut/config${config}.nii.gz"}
    args: {counts-heart: "${noise}", seed: "${seed}-r${replicate}-${noise}-cut-config${config}", quiet: true}

  - id: recon_cut
    description: OSEM of the cut acquisition with the cut mu-map (its field of view travels in the sidecar)
    command: reconstruct
    matrix: {replicate: "${replicates}", noise: "${fov_noise}", config: [1, 2]}
    inputs: {projections: "proj/r${replicate}/${noise}_cut/config${config}.nii.gz",
             mu: "phantom_cut/config${config}/mu.nii.gz"}
    outputs: {output: "recon/r${replicate}/${noise}_cut/config${config}.nii.gz"}
    args: {iterations: "${iterations}", subsets: "${subsets}", quiet: true}

  - id: estimate_cut
    command: estimate
    matrix: {replicate: "${replicates}", noise: "${fov_noise}", method: [gcom, pa]}
    inputs: {reference: "recon/r${replicate}/${noise}_cut/config1.nii.gz",
             moving: ["recon/r${replicate}/${noise}_cut/config2.nii.gz"]}
    outputs: {output: "motion/r${replicate}/${noise}_cut/${method}.json"}
    args: {method: "${method}", quiet: true}

  - id: estimate_refine_cut
    command: estimate
    matrix: {replicate: "${replicates}", noise: "${fov_noise}"}
    inputs: {reference: "recon/r${replicate}/${noise}_cut/config1.nii.gz",
             moving: ["recon/r${replicate}/${noise}_cut/config2.nii.gz"]}
    outputs: {output: "motion/r${replicate}/${noise}_cut/refine.json"}
    args: {method: gcom, refine: true, quiet: true}

  - id: report
    python: gcomreg.studies.mcat:report
    inputs:
      truth: phantom/config2/motion.json
      object: phantom/config1/activity.nii.gz
      labels: phantom/config1/labels.nii.gz
      estimates_nf: "${estimate_nf.output}"
      refined_nf: "${estimate_refine_nf.output}"
      sums_nf: "${sum_nf.output}"
      sums_true_nf: "${sum_true_nf.output}"
      sums_none_nf: "${sum_none_nf.output}"
      mc_none_nf: "${mc_none_nf.output}"
      mc_true_nf: "${mc_true_nf.output}"
      mc_est_nf: "${mc_est_nf.output}"
      estimates: "${estimate.output}"
      refined: "${estimate_refine.output}"
      sums: "${sum.output}"
      sums_true: "${sum_true.output}"
      sums_none: "${sum_none.output}"
      mc_none: "${mc_none.output}"
      mc_true: "${mc_true.output}"
      mc_est: "${mc_est.output}"
      mu_reference: "${estimate_refmu.output}"
      mu_reference_refine: "${estimate_refine_refmu.output}"
      mu_realigned_pa: "${realign_pa.output}"
      mu_realigned_refine: "${realign_refine.output}"
      truth_cut: phantom_cut/config2/motion.json
      estimates_cut: "${estimate_cut.output}"
      refined_cut: "${estimate_refine_cut.output}"
    params: {noisy: "${noisy}", replicates: "${replicates}", size: "${size}", views: "${views}",
             iterations: "${iterations}", subsets: "${subsets}", seed: "${seed}", oversample: "${oversample}",
             axial_fov_mm: "${axial_fov_mm}"}
    outputs:
      report: report.md
      results: results.json
      fig1: fig1_sums.png
      fig2: fig2_mc.png
      fig_cardiac: fig_cardiac.png
