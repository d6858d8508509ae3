algo: recurrent-ppo
env_id: obsgym/LTIGain-v0
seed: 1
n_timesteps: 100000
hyperparams:
  n_envs: 4
  n_timesteps: 100000
  policy: MlpLstmPolicy
  n_steps: 200
  batch_size: 200
  n_epochs: 10
  gamma: 0.5
  gae_lambda: 0.9
  learning_rate: 0.0003
  callback:
  - train.sb3.zoo_callback.ZooMSEEvalCallback:
      n_eval_episodes: 64
  policy_kwargs:
    log_std_init: -2.0
    lstm_hidden_size: 64
    net_arch:
    - 64
  env_kwargs: {}
env_kwargs: {}
hyperparams_file: train/hyperparams/ppo_lstm.yml
hyperparams_key: obsgym/LTIGain-v0
overrides:
  hyperparams: {}
  env_kwargs: {}
torch_threads: 1
validation_seed: 5000
validate_distributions: false
checkpoint_every_s: 300.0
command: obsgym train --algo recurrent-ppo --env obsgym/LTIGain-v0 --seed 1 --runs-dir
  agents
versions:
  python: 3.11.7
  numpy: 2.4.6
  torch: 2.13.0+cpu
  stable-baselines3: 2.9.2
  sb3-contrib: 2.9.2
  gymnasium: 1.4.0
  obsgym: 0.1.0
run_dir: agents/obsgym_LTIGain-v0/recurrent-ppo_1_20261225-154850
