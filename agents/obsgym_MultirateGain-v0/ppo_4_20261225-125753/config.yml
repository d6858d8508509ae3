algo: ppo
env_id: obsgym/MultirateGain-v0
seed: 4
n_timesteps: 3000000
hyperparams:
  n_envs: 8
  n_timesteps: 3000000
  policy: MlpPolicy
  env_kwargs:
    history: 4
  env_wrapper:
  - train.sb3.gym_wrappers.RewardTransformWrapper:
      kind: log
  callback:
  - train.sb3.zoo_callback.ZooMSEEvalCallback:
      n_eval_episodes: 64
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.5
  gae_lambda: 0.9
  learning_rate: 0.0003
  ent_coef: 0.0
  policy_kwargs:
    log_std_init: -2.5
    net_arch:
    - 64
    - 64
env_kwargs:
  history: 4
hyperparams_file: train/hyperparams/ppo.yml
hyperparams_key: obsgym/MultirateGain-v0
overrides:
  hyperparams: {}
  env_kwargs: {}
torch_threads: 1
validation_seed: 5000
validate_distributions: false
checkpoint_every_s: 300.0
command: obsgym train --algo ppo --env obsgym/MultirateGain-v0 --seed 4 --runs-dir
  agents
versions:
  python: 3.11.7
  numpy: 2.4.6
  torch: 2.13.0+cpu
  stable-baselines3: 2.9.2
  sb3-contrib: 2.9.2
  gymnasium: 1.4.0
  obsgym: 0.1.0
run_dir: agents/obsgym_MultirateGain-v0/ppo_4_20261225-125753
