schema: gcomreg-workflow/1
name: pet_head_motion
description: >
  Dynamic PET (issue 23, the paper's future work): frame-by-frame head motion from the frames themselves.
  The dynamic brain phantom (grey and white matter, ventricles, skull and scalp, the neck cut by the axial
  field of view; FDG-like kinetics, early perfusion- and blood-dominated frames, late uptake-dominated
  ones), 30 frames of 10 s to 5 min with the head drifting and jumping, simulated in the image domain (no PET
  physics yet), at two count levels; every replicate has its own noise and its own head motion. Each frame is
  estimated against the late-mean reference by gcom, pa and gcom + refine (the early-frame rule on), and by
  elastix and ANTs (antspyx, when installed) against the same reference image; the motion-free phantom gives
  the region time-activity curves the corrected ones are compared with. The report tests the goals of issue 23.

vars:
  size: 128            # grid N^3 (256 mm cube: 2 mm voxels at 128, 4 mm at 64)
  doses: ["3e8", "3e7"]    # counts of the whole 75-min scan on the grid (frames from about 1e4 to 2e7)
  replicates: 10       # replicate r: noise seed "${seed}-r<r>-<dose>", head motion "${seed}-r<r>"
  seed: 2023
  interp: cubic        # interpolation that moves the frames back for the TACs (linear/gaussian blur thin grey matter by ~5 %)
  elastix_iterations: 250   # per resolution (3 resolutions)

profiles:
  full: {}
  quick: {size: 64, replicates: 5}
  tiny: {size: 16, replicates: 2, doses: ["3e8"], elastix_iterations: 20}

steps:
  - id: simulate
    description: the phantom with head motion (pet.nii.gz + BIDS-PET pet.json, true poses motion.json, labels)
    command: simulate pet-brain
    matrix: {replicate: "${replicates}", dose: "${doses}"}
    outputs: {output: "sim/r${replicate}/${dose}"}
    args: {size: "${size}", total-counts: "${dose}", seed: "${seed}-r${replicate}-${dose}",
           motion-seed: "${seed}-r${replicate}", quiet: true}

  - id: still
    description: the same phantom motion-free, with its own noise (the TACs' comparison)
    command: simulate pet-brain
    matrix: {replicate: "${replicates}", dose: "${doses}"}
    outputs: {output: "still/r${replicate}/${dose}"}
    args: {size: "${size}", total-counts: "${dose}", seed: "${seed}-r${replicate}-${dose}-still", no-motion: true,
           quiet: true}

  - id: estimate
    command: estimate
    matrix: {replicate: "${replicates}", dose: "${doses}", method: [gcom, pa]}
    inputs: {reference: "sim/r${replicate}/${dose}/pet.nii.gz"}
    outputs: {output: "motion/r${replicate}/${dose}/${method}.json"}
    args: {method: "${method}", reference-frame: late-mean, quiet: true}

  - id: estimate_refine
    description: gcom + refine; its reference image is the peers' reference
    command: estimate
    matrix: {replicate: "${replicates}", dose: "${doses}"}
    inputs: {reference: "sim/r${replicate}/${dose}/pet.nii.gz"}
    outputs:
      output: "motion/r${replicate}/${dose}/refine.json"
      reference-out: "motion/r${replicate}/${dose}/reference.nii.gz"
      confounds-out: "motion/r${replicate}/${dose}/refine_confounds.tsv"
    args: {method: gcom, refine: true, reference-frame: late-mean, quiet: true}

  - id: elastix
    description: elastix rigid (Euler, normalised correlation) of every frame to the same reference image
    python: gcomreg.studies.pet_head_motion:elastix_frames
    matrix: {replicate: "${replicates}", dose: "${doses}"}
    inputs: {series: "sim/r${replicate}/${dose}/pet.nii.gz", reference: "motion/r${replicate}/${dose}/reference.nii.gz"}
    outputs: {motion: "motion/r${replicate}/${dose}/elastix.json"}
    params: {iterations: "${elastix_iterations}"}

  - id: ants
    description: ANTs rigid (antspyx, an optional extra) of every frame to the same reference image
    python: gcomreg.studies.pet_head_motion:ants_frames
    matrix: {replicate: "${replicates}", dose: "${doses}"}
    inputs: {series: "sim/r${replicate}/${dose}/pet.nii.gz", reference: "motion/r${replicate}/${dose}/reference.nii.gz"}
    outputs: {motion: "motion/r${replicate}/${dose}/ants.json"}

  - id: report
    python: gcomreg.studies.pet_head_motion:report
    inputs:
      series: "${simulate.output}"
      still: "${still.output}"
      gcom_pa: "${estimate.output}"
      refine: "${estimate_refine.output}"
      elastix: "${elastix.motion}"
      ants: "${ants.motion}"
    params: {size: "${size}", replicates: "${replicates}", doses: "${doses}", seed: "${seed}", interp: "${interp}"}
    outputs:
      report: report.md
      results: results.json
      fig_errors: fig_errors_counts.png
      fig_traces: fig_motion_traces.png
      fig_tacs: fig_tacs.png
