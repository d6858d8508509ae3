# PPO (stable-baselines3) hyperparameters per obsgym id, valid for rl-zoo3 as they are
# (python -m rl_zoo3.train --algo ppo --env obsgym/LTIGain-v0 --gym-packages obsgym
#  --conf-file train/hyperparams/ppo.yml) and read by `obsgym train`.
#
# Besides PPO's own arguments an entry holds only keys rl-zoo3 reads (train/entries.py):
# n_envs, n_timesteps, policy, env_kwargs, normalize (VecNormalize arguments),
# env_wrapper (obsgym's Gymnasium wrappers, train/sb3/gym_wrappers.py, innermost first:
# rl-zoo3 wraps every sub-env with them, `obsgym train` runs their native counterparts)
# and callback (train.sb3.zoo_callback.ZooMSEEvalCallback: the MSE-in-dB evaluation;
# eval_freq in total env steps, n_eval_episodes). `default` is used for ids without an
# entry. Their scores: the leaderboard (docs/leaderboard.md).
#
# What matters here (more than network size): the exploration scale (log_std_init; SB3's
# default 0 explores with gains of the size of the whole action box and learns nothing)
# and the discount (an estimate's effect on future errors is short-lived; an Estimate env's
# action has no effect on the future at all, so gamma = 0 there).

default:
  n_envs: 8
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.5
  gae_lambda: 0.9
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  env_wrapper:
    - train.sb3.gym_wrappers.RewardTransformWrapper: {kind: log}
  callback:
    - train.sb3.zoo_callback.ZooMSEEvalCallback: {n_eval_episodes: 64}
  policy_kwargs:
    log_std_init: -2.5
    net_arch: [64, 64]

# The main job's agent (obsgym report --quick): an absolute gain in [-2, 2] normalised units
# (the env's gain_scale), history 1. About 2 minutes on one core. Validation on 512 episodes:
# the agent ends within about 0.1 dB of the Kalman filter, and 64 episodes give a +-0.13 dB
# interval per point of the learning curve, 512 about +-0.06 dB (at about 1 s per evaluation).
obsgym/LTIGain-v0:
  n_envs: 4
  n_timesteps: !!float 6e5
  policy: MlpPolicy
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.5
  gae_lambda: 0.9
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  callback:
    - train.sb3.zoo_callback.ZooMSEEvalCallback: {n_eval_episodes: 512}
  policy_kwargs:
    log_std_init: -2.0
    net_arch: [64, 64]

# A memoryless estimate needs a window: history 8 frames of [y, mask, u]. The best linear
# window estimator is within 0.03 dB of the Kalman filter for H >= 8, so the policy mean is
# linear in the window (pi: []); the value function is an MLP. gamma = 0: the action never
# changes the future (a contextual bandit).
obsgym/LTIEstimate-v0:
  n_envs: 8
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  env_kwargs: {history: 8}
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.0
  gae_lambda: 0.0
  learning_rate: lin_3e-4
  ent_coef: 0.0
  callback:
    - train.sb3.zoo_callback.ZooMSEEvalCallback: {n_eval_episodes: 64}
  policy_kwargs:
    log_std_init: -2.5
    net_arch: {pi: [], vf: [64, 64]}

# Periodic gains from the phase one-hot; history 4 lets the policy see the start of the
# episode (zero frames), where the time-varying Kalman gain differs most. Rewards: log
# transform (a wrong gain costs up to -1e9 per step before the divergence test fires, which
# breaks the value function). The divergence penalty is the env's derived default (2.46e11
# per remaining step here, above the largest cost of a step that does not diverge); the
# entry used to set 1e10, against an older default of 100 per step, and 1e10 is below that
# largest cost.
obsgym/MultirateGain-v0:
  n_envs: 8
  n_timesteps: !!float 3e6
  policy: MlpPolicy
  env_kwargs: {history: 4}
  env_wrapper:
    - train.sb3.gym_wrappers.RewardTransformWrapper: {kind: log}
  callback:
    - train.sb3.zoo_callback.ZooMSEEvalCallback: {n_eval_episodes: 64}
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.5
  gae_lambda: 0.9
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  policy_kwargs:
    log_std_init: -2.5
    net_arch: [64, 64]

# Outliers: residual learning around the best analytic outlier baseline (allowed on this id).
# train.sb3.gym_wrappers.Chi2GateWrapper (natively train.sb3.wrappers.Chi2Gate) runs
# robust_chi2 (chi-square channel-gated Kalman filter) on the env's
# own estimate; the policy's per-sensor action can only down-weight a sample the gate accepted
# (w = clip((1 + a) / 0.8, 0, 1): a >= -0.2 is robust_chi2 exactly, a = -1 rejects), and sees
# the gate's whitened innovations and the leave-one-out normalised innovations (a replaced
# sample inside the gate is inconsistent with the other sensor). reward: residual trains on
# the error saved over robust_chi2 on the same episode (an action-independent shift of the
# reward). gain_scale 10: the filter's gains after rejections leave the registered box (3).
# The env's residual/reference_in_obs kwargs are not used.
obsgym/OutlierGain-v0:
  n_envs: 8
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  env_kwargs: {history: 2, gain_scale: 10.0}
  normalize: {norm_obs: false, norm_reward: true}
  env_wrapper:
    - train.sb3.gym_wrappers.Chi2GateWrapper:
        {baseline: robust_chi2, dead_zone: 0.2, reward: residual}
    - train.sb3.gym_wrappers.InnovationLogWrapper
  callback:
    - train.sb3.zoo_callback.ZooMSEEvalCallback: {n_eval_episodes: 200}
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.5
  gae_lambda: 0.9
  learning_rate: !!float 1e-4
  ent_coef: 0.0
  policy_kwargs:
    log_std_init: -2.0
    net_arch: [64, 64]

# Uncertain models: k and c of the spring-damper are drawn per
# episode, 0 dB is the clairvoyant Kalman filter, the nominal one sits about +4 dB above it.
# Gain: the observer runs the nominal model; the agent corrects the nominal Kalman gain
# (residual: a zero action is the nominal filter) from a window of 16 frames of innovations,
# priors and inputs, which carry the information about k and c. gamma 0.9: a gain acts on
# the observer's memory. Innovations whitened and log-compressed (InnovationLogWrapper).
# Measured: +3.46 dB vs the clairvoyant bound (nominal +3.84, mmae +0.93),
# 62 min for 1M steps on the heavily shared machine; 4,822 steps/s (1M in about 3.5 min)
# with one core to itself.
obsgym/MismatchGain-v0:
  n_envs: 8
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  env_kwargs: {history: 16, residual: true}
  env_wrapper:
    - train.sb3.gym_wrappers.InnovationLogWrapper
    - train.sb3.gym_wrappers.RewardTransformWrapper: {kind: log}
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.9
  gae_lambda: 0.9
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  callback:
    - train.sb3.zoo_callback.ZooMSEEvalCallback: {n_eval_episodes: 64}
  policy_kwargs:
    log_std_init: -3.0
    net_arch: [64, 64]

# Estimate: a memoryless estimate from a window of 32 frames of [y, mask, u] (the damping is
# slow: the least-squares linear window estimator gains from long windows); gamma = 0, the
# action never changes the future. residual is not allowed on ids with unknowns (its base
# would be the clairvoyant estimate). Measured: +2.32 dB (40 % of the nominal gap), 69 min
# under heavy load; 3,818 steps/s with one core to itself; 5M steps (16.7 min) gave +2.27 dB
# (41 %), so the entry keeps 1M.
obsgym/MismatchEstimate-v0:
  n_envs: 8
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  env_kwargs: {history: 32}
  callback:
    - train.sb3.zoo_callback.ZooMSEEvalCallback: {n_eval_episodes: 64}
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.0
  gae_lambda: 0.0
  learning_rate: lin_3e-4
  ent_coef: 0.0
  policy_kwargs:
    log_std_init: -2.5
    net_arch: [128, 128]
