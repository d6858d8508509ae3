algo: gru
env_id: obsgym/CanonicalRotatedEstimate-v0
seed: 4
n_timesteps: 4000000
hyperparams:
  n_timesteps: 4000000
  learning_rate: 0.002
  lr_schedule: constant
  weight_decay: 0.0
  batch_size: 32
  tbptt: 0
  n_train_episodes: 1024
  fresh_data: true
  grad_clip: 1.0
  eval_freq: 200000
  n_eval_episodes: 256
  patience: 10
  env_kwargs: {}
  hidden_size: 64
  num_layers: 1
  squash: false
env_kwargs: {}
hyperparams_file: train/hyperparams/gru.yml
hyperparams_key: obsgym/CanonicalRotatedEstimate-v0
overrides:
  hyperparams: {}
  env_kwargs: {}
torch_threads: 1
validation_seed: 5000
checkpoint_every_s: 300.0
device: cpu
timesteps_unit: training sequence steps (episodes x steps through forward and backward)
command: obsgym train --algo gru --env obsgym/CanonicalRotatedEstimate-v0 --seed 4
  --runs-dir agents
versions:
  python: 3.11.7
  numpy: 2.4.6
  torch: 2.13.0+cpu
  stable-baselines3: 2.9.2
  sb3-contrib: 2.9.2
  gymnasium: 1.4.0
  obsgym: 0.1.0
run_dir: agents/obsgym_CanonicalRotatedEstimate-v0/gru_4_20261225-160358
dims:
  n: 2
  m: 1
  p: 2
  horizon: 100
training_seeds: 5000000 + j
