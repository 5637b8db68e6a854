# python -m learned.train_inverse --settings configs/inverse.yaml  (LightningCLI; see learned/train_inverse.py)
# The inverse model (target omega, t_launch -> 41 force knots) for the rotordynamics physics, CPU.
seed_everything: 0
trainer:
  max_epochs: 8                    # after the warm start on the switch family (see learned/inversion/system.py)
  accelerator: cpu
  devices: 1
  log_every_n_steps: 1
  gradient_clip_val: 1.0
  default_root_dir: out/inverse
  num_sanity_val_steps: 0
  logger: true   # true: CSVLogger under default_root_dir/csv (learned/train_inverse.py)
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val/loss
        mode: min
        save_last: true
        filename: "epoch{epoch:03d}"
        auto_insert_metric_name: false
    - class_path: lightning.pytorch.callbacks.EarlyStopping
      init_args:
        monitor: val/loss
        mode: min
        patience: 4
model:
  physics: configs/catapult.yaml   # or a sysid.fit params.yaml
  hybrid: null                     # or a learned.train checkpoint: train for the hybrid model
  box: [76.0, 104.0, 0.04, 0.2]    # target box (omega_lo, omega_hi [rad/s], t_lo, t_hi [s])
  knot_dt: 0.005
  horizon: 0.2
  hidden: [64, 64, 64]
  reach_hidden: [32, 32]
  lr: 0.00005
  smooth_weight: 0.001
  fallback_weight: 10.0
  parametrisation: switch          # knots: one output per knot (fitted to the step-like shooting solutions)
  family_grid: [33, 161]           # switch family simulated for the warm start (n_s, n_a)
  warm_steps: 500                  # L-BFGS iterations of the warm start (knots: Adam steps)
  reach_steps: 2000
data:
  grid: [24, 16]
  samples_per_epoch: 512
  batch_size: 64
  jitter: 0.5
  val_targets: 48
