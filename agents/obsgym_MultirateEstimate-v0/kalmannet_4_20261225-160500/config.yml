algo: kalmannet
env_id: obsgym/MultirateEstimate-v0
seed: 4
n_timesteps: 6000000
hyperparams:
  n_timesteps: 6000000
  learning_rate: 0.001
  lr_schedule: constant
  weight_decay: 0.0
  batch_size: 32
  tbptt: 0
  n_train_episodes: 1024
  fresh_data: true
  grad_clip: 1.0
  eval_freq: 240000
  n_eval_episodes: 256
  patience: 10
  env_kwargs: {}
  in_mult: 5
  out_mult: 40
  hidden_mult: 1
  squash: false
env_kwargs: {}
hyperparams_file: train/hyperparams/kalmannet.yml
hyperparams_key: obsgym/MultirateEstimate-v0
overrides:
  hyperparams: {}
  env_kwargs: {}
torch_threads: 1
validation_seed: 5000
checkpoint_every_s: 300.0
device: cpu
timesteps_unit: training sequence steps (episodes x steps through forward and backward)
command: obsgym train --algo kalmannet --env obsgym/MultirateEstimate-v0 --seed 4
  --runs-dir agents
versions:
  python: 3.11.7
  numpy: 2.4.6
  torch: 2.13.0+cpu
  stable-baselines3: 2.9.2
  sb3-contrib: 2.9.2
  gymnasium: 1.4.0
  obsgym: 0.1.0
run_dir: agents/obsgym_MultirateEstimate-v0/kalmannet_4_20261225-160500
dims:
  n: 3
  m: 1
  p: 2
  horizon: 240
training_seeds: 5000000 + j
