# python -m learned.train --config configs/residual.yaml  (LightningCLI; see learned/train.py)
# The residual rotor force network trained on the bundled synthetic dataset, CPU, a few minutes.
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
  hidden: [32, 32]
  f_scale: 3.0
  v_gate: 0.5
  v_rest: 0.01
  lr: 0.0003
  loss: soft_l1
  weight_decay: 0.0001
  output_penalty: 0.01
  angle_scale: 0.05
  rate_scale: 5.0
  dt: 0.001
data:
  dataset: datasets/virtual-rig-v1
  fit_report: null
  val_fraction: 0.25
  split_seed: 0
  batch_size: 16
  sample_hz: 1000.0
