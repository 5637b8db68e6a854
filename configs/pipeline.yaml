# python -m learned.pipeline --dataset DIR --out RUN_DIR [--settings configs/pipeline.yaml] [--preset tiny]
# Settings of every stage (learned/orchestration/settings.py: DEFAULT_SETTINGS lists them; unknown keys are errors).
# The defaults aim at < 20 min for datasets/virtual-rig-v1 on the 2-core CPU.
seed: 0
fit:
  exclude_below: 88.0      # rad/s: fit the physics where it holds (bundled data: above ~88 rad/s); the residual learns the rest; null: every profile
  starts: 2
  fit: null                # null: sysid.fit's default parameters
  friction: null
  extra_args: []
residual:
  max_epochs: 30
  # more LightningCLI arguments for learned.train. configs/residual.yaml is tuned for
  # datasets/virtual-rig-v2 (a film that drags up to ~1 m/s, residual up to 5 N, cosine schedule);
  # these pin the settings the pipeline's numbers for virtual-rig-v1 were measured with.
  extra_args: ["--model.v_gate", "0.5", "--model.f_scale", "3.0", "--model.lr", "0.0003",
               "--model.lr_schedule", "constant", "--model.friction_law", "null", "--data.split", "random",
               "--data.val_fraction", "0.25", "--model.launch_weight", "0.0"]
inverse:
  max_epochs: 25
  extra_args: ["--data.grid", "[16, 12]"]   # more LightningCLI arguments for learned.train_inverse (a coarser shooting table than configs/inverse.yaml: the export refines)
  physics_variant: true    # also train the physics-only inverse (needed by closed_loop)
reachable:
  n_t: 8                   # launch times of the boundary search (0.03 .. 0.15 s, extended)
  max_iter: 25
  continuation_rounds: 1
grid:                      # export grid: n_omega x n_t targets inside the reachable set's range
  n_omega: 8
  n_t: 8
  omega_margin_rad_s: 0.5
  t_margin_s: 0.002
export:
  extra_args: ["--refine"]   # refine the inverse model's knots with the warm-started shooting solver
firmware:
  build: true              # build with make when avr-gcc is installed
  make_timeout_s: 300
closed_loop:
  variations: 3            # extra varied-rig draws per target (0: base truth only)
  seed: 0
  split_rad_s: 80.0
presets:
  tiny:                    # tests: 1 epoch each, a 3 x 3 grid, a coarse reachable set
    fit: {starts: 1, exclude_below: null}
    residual: {max_epochs: 1}
    inverse:
      max_epochs: 1
      extra_args: ["--data.grid", "[2, 2]", "--data.samples_per_epoch", "16", "--data.val_targets", "4",
                   "--model.warm_steps", "30", "--model.reach_steps", "30"]
    reachable: {n_t: 3, max_iter: 8, continuation_rounds: 0}
    grid: {n_omega: 3, n_t: 3}
    export: {extra_args: ["--refine"]}   # 1-epoch inverse nets call every target unreachable: refine by shooting
    closed_loop: {variations: 1}
