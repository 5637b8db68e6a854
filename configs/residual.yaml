# python -m learned.train --settings configs/residual.yaml  (LightningCLI; see learned/train.py)
# The residual rotor force network trained on the bundled synthetic dataset datasets/virtual-rig-v2
# (launches from 76 to 97 rad/s, 8 profiles below 80 by the median over trials), CPU, about 9-14 minutes.
seed_everything: 0
trainer:
  max_epochs: 60
  accelerator: cpu
  devices: 1
  log_every_n_steps: 1
  gradient_clip_val: 1.0
  default_root_dir: out/residual
  num_sanity_val_steps: 0
  logger: true   # true: CSVLogger under default_root_dir/csv (learned/train.py); or a class_path/init_args logger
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
        patience: 20
model:
  physics: configs/catapult.yaml   # or a sysid.fit params.yaml
  friction_law: stribeck           # the file's static/stribeck_velocity, static level decaying to Coulomb: a
                                   # rest-gated residual cannot supply the Coulomb law's jump at v = 0+
  hidden: [32, 32]
  f_scale: 5.0                     # N: the film drags up to ~4 N
  v_gate: 1.0                      # m/s: the correction fades above ~1 m/s of rotor speed
  v_rest: 0.01
  lr: 0.001
  lr_schedule: cosine              # to lr/20 over max_epochs
  loss: soft_l1
  weight_decay: 0.0001
  output_penalty: 0.01
  angle_scale: 0.05
  rate_scale: 5.0
  launch_weight: 1.0               # the recorded launch rate vs the simulated launch event (the rate mask stops
                                   # 2 ms before launch); on v2 it lowered every held-out error (2 seeds)
  dt: 0.001
data:
  dataset: datasets/virtual-rig-v2
  split: stratified                # one held-out profile per launch-speed stratum: both regimes validated
  fit_report: null
  val_fraction: 0.3                # 9 of 29 launching profiles of v2 (2 of them below 80 rad/s: h20, k07)
  split_seed: 2                    # seed 0 now holds out h26, which the launch detector reads at 80.2 rad/s
  batch_size: 16
  sample_hz: 1000.0
