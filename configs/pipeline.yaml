# python -m learned.pipeline --dataset DIR --out RUN_DIR [--settings configs/pipeline.yaml] [--preset tiny]
# Settings of every stage (learned/orchestration/settings.py: DEFAULT_SETTINGS lists them; unknown keys are errors).
# The defaults aim at <= 6 min for datasets/virtual-rig-v1 on the 2-core CPU (docs/measurements.md: per stage).
seed: 0
fit:
  exclude_below: 88.0      # rad/s: fit the physics where it holds (bundled data: above ~88 rad/s); the residual learns the rest; null: every profile
  starts: 2
  fit: null                # null: sysid.fit's default parameters
  friction: null
  extra_args: []
residual:
  max_epochs: 8            # on virtual-rig-v1 the validation loss is flat after ~5 epochs (30 epochs: best 0.0139, epoch 5: 0.0141)
  # more LightningCLI arguments for learned.train. configs/residual.yaml is tuned for
  # datasets/virtual-rig-v2 (a film that drags up to ~1 m/s, residual up to 5 N, cosine schedule);
  # these pin the settings the pipeline's numbers for virtual-rig-v1 were measured with.
  extra_args: ["--model.v_gate", "0.5", "--model.f_scale", "3.0", "--model.lr", "0.0003",
               "--model.lr_schedule", "constant", "--model.friction_law", "null", "--data.split", "random",
               "--data.val_fraction", "0.25", "--model.launch_weight", "0.0"]
inverse:                   # trained only with export.source: inverse
  max_epochs: 8            # after the warm start on the switch family (configs/inverse.yaml's default)
  extra_args: ["--data.grid", "[16, 12]"]   # more LightningCLI arguments for learned.train_inverse (a coarser shooting table than configs/inverse.yaml)
reachable:
  n_t: 8                   # launch times of the boundary search (0.03 .. 0.15 s, extended)
  max_iter: 25
  continuation_rounds: 0   # 1: a continuation pass on failed boundary points (same export grid on virtual-rig-v1, 2026-12-17; ~25 % more time)
grid:                      # export grid: n_omega x n_t targets inside the reachable set's range
  n_omega: 8
  n_t: 8
  omega_margin_rad_s: 0.5
  t_margin_s: 0.002
export:
  source: shooting         # the shooting solver on the hybrid model, cold from its seed library (an amortised
                           # inverse: 2 s for 225 targets); "inverse": train the inverse models and export their knots
  physics_table: false     # true: also the physics-only table and its closed loop, for comparison
  extra_args: []           # with source inverse: ["--refine"] refines the inverse model's knots by shooting
  robust_friction_scale: 1.2  # every profile must still make a full stroke with 1.2x the fitted friction, else it is
                           # re-solved from its robust neighbours' knots (a dip that barely releases fizzles on a rig; 0: off)
firmware:
  build: true              # build with make when avr-gcc is installed
  make_timeout_s: 300
closed_loop:
  variations: 3            # extra varied-rig draws per target (0: base truth only)
  seed: 0
  split_rad_s: 80.0
rounds:                    # the recording loop (--rounds N, or --dataset BASE --dataset RECORDINGS)
  trials: 3                # trials a profile in the export's recording plan
  retrain: false           # true: refit and retrain on base + recordings (slower than a first pass)
  recording_weight: 3.0    # with retrain: a recorded trial of the table weighs this many base trials
  max_knot_move_N: 3.0     # trust region: corrected knots further than this from the recorded ones keep those
  max_move_rad_s: 15.0     # a recording further than this (or max_move_s) from the model is a fizzle or a misread
  max_move_s: 0.05         # launch, not a model error: it moves no target (v2's film delays launches by ~17 ms)
  learning_gain_omega: 0.7 # a target moves by this share of its recorded miss (iterative learning control's gain;
  learning_gain_t: 0.8     # < 1: converges where the rig moves further than the model, 1: target - error)
  robust_friction_scale: 2.0  # a corrected profile that fails a full stroke with this many times the fitted
                           # friction, where its recorded knots pass, moves only part of its step (0: off)
presets:
  virtual-rig-v2:          # datasets/virtual-rig-v2: every profile fitted, configs/residual.yaml's own settings
    fit: {exclude_below: null}  # (tuned for v2's film), 30 epochs; the loop's learning steps may move a knot
    residual: {max_epochs: 30, extra_args: []}   # by up to 6 N (the film shifts launches by ~17 ms)
    rounds: {max_knot_move_N: 6.0}
  tiny:                    # tests: 1 epoch each, a 3 x 3 grid, a coarse reachable set
    fit: {starts: 1, exclude_below: null}
    residual: {max_epochs: 1}
    inverse:
      max_epochs: 1
      extra_args: ["--data.grid", "[2, 2]", "--data.samples_per_epoch", "16", "--data.val_targets", "4",
                   "--model.warm_steps", "30", "--model.reach_steps", "30"]
    reachable: {n_t: 3, max_iter: 8, continuation_rounds: 0}
    grid: {n_omega: 3, n_t: 3}
    closed_loop: {variations: 1}
