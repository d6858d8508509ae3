# KalmanNet (architecture 2, with masks): train/supervised/models.py, keys in
# train/supervised/config.py. n_timesteps counts training sequence steps (every
# episode step through a forward and backward pass). Missing keys take the
# defaults of train/supervised/config.py.
default:
  n_timesteps: 2000000
  learning_rate: 0.001
  batch_size: 32
  n_train_episodes: 1024
  eval_freq: 100000
  n_eval_episodes: 256
  patience: 10
  in_mult: 5
  out_mult: 40
  hidden_mult: 1

# About 1.5M sequence steps reach the Kalman filter's validation MSE within 0.01 dB
#; the cosine schedule settles the gain at the end.
obsgym/LTIEstimate-v0:
  n_timesteps: 1500000
  learning_rate: 0.001
  lr_schedule: cosine
  batch_size: 32
  n_train_episodes: 1024
  eval_freq: 100000
  n_eval_episodes: 256
  patience: 6
  in_mult: 5
  out_mult: 40
  hidden_mult: 1

# Masks: unsampled channels get no update and zero features. Still improving at 3M
# steps with a constant learning rate.
obsgym/MultirateEstimate-v0:
  n_timesteps: 6000000
  learning_rate: 0.001
  batch_size: 32
  n_train_episodes: 1024
  eval_freq: 240000
  n_eval_episodes: 256
  patience: 10
  in_mult: 5
  out_mult: 40
  hidden_mult: 1

# Outliers hundreds of scales away: asinh of the scaled features (squash), truncated
# BPTT over 50 steps (more updates per sequence step), cosine learning rate.
obsgym/OutlierEstimate-v0:
  n_timesteps: 1500000
  learning_rate: 0.001
  lr_schedule: cosine
  batch_size: 32
  tbptt: 50
  n_train_episodes: 1024
  eval_freq: 150000
  n_eval_episodes: 256
  patience: 10
  in_mult: 5
  out_mult: 40
  hidden_mult: 1
  squash: true

# Uncertain model: KalmanNet keeps
# the NOMINAL model's predict and update, so the learned gain is its only lever against the
# wrong model. The paper's sizes; 6M steps with a cosine schedule (validation flat from
# about 4M; larger GRUs, hidden_mult 4 or 8, learned no better or diverged). It closes 23 %
# of the nominal filter's gap (+2.97 dB; mmae +0.93): a gain times the innovation cannot
# supply the model correction the nominal predict misses. About 4 min.
obsgym/MismatchEstimate-v0:
  n_timesteps: 6000000
  learning_rate: 0.001
  lr_schedule: cosine
  batch_size: 32
  n_train_episodes: 1024
  eval_freq: 200000
  n_eval_episodes: 256
  patience: 10
  in_mult: 5
  out_mult: 40
  hidden_mult: 1

# The same estimator as a gain agent: trained on the same episodes (a Gain id's episodes
# are its Estimate id's), scored through the Gain env, whose nominal observer applies
# KalmanNet's gain (train.supervised.policy.LearnedGainPolicy).
obsgym/MismatchGain-v0:
  n_timesteps: 6000000
  learning_rate: 0.001
  lr_schedule: cosine
  batch_size: 32
  n_train_episodes: 1024
  eval_freq: 200000
  n_eval_episodes: 256
  patience: 10
  in_mult: 5
  out_mult: 40
  hidden_mult: 1

# Unknown noise statistics on a correct model (the Q and R factors are drawn per episode),
# the setting KalmanNet was designed for. Seeds 0-2 on the 1000 report episodes (the
# leaderboard): IQM +1.449 dB (95 % CI +1.092, +1.743), +1.078 dB above the Bayes bound of
# MSE dB (bayes_weighted, +0.371); it closes 39 % of the nominal filter's gap (+2.381 dB).
# Each seed's validation MSE is flat from its first evaluation (300k steps) to the end (6M
# steps). Training: 389 s per seed (wall time, one torch thread, one training per core).
obsgym/NoiseShiftEstimate-v0:
  n_timesteps: 6000000
  learning_rate: 0.001
  lr_schedule: cosine
  batch_size: 32
  n_train_episodes: 4096
  fresh_data: false
  eval_freq: 300000
  n_eval_episodes: 256
  patience: 10
  in_mult: 5
  out_mult: 40
  hidden_mult: 1

# The KalmanNet paper's canonical pair (1/r^2 = 0 dB, nu = -20 dB, T = 100). The default
# budget (2M steps over 1024 episodes, constant rate) stopped at +0.135 dB on
# CanonicalEstimate-v0 (IQM of 3 seeds, 1000 report episodes) against the Kalman filter's
# +0.012, and at +0.773 dB on CanonicalRotatedEstimate-v0. Three times the steps over four
# times the episodes with a cosine schedule, on the leaderboard (5 seeds each, 1000 report
# episodes): CanonicalEstimate-v0 IQM +0.043 dB (seeds +0.034, +0.042, +0.044, +0.043; seed
# 4 diverged in its first epoch, every later batch non-finite and skipped: +47.6 dB);
# CanonicalRotatedEstimate-v0 IQM +0.398 dB (+0.386 to +0.426) against the clairvoyant
# filter's +0.016 and the nominal one's +8.658. Every seed's last two validations agree within
# their interval. About 400 s per seed (wall time, one torch thread, one training per core).
obsgym/CanonicalEstimate-v0:
  n_timesteps: 6000000
  learning_rate: 0.001
  lr_schedule: cosine
  batch_size: 32
  n_train_episodes: 4096
  eval_freq: 300000
  n_eval_episodes: 256
  patience: 20
  in_mult: 5
  out_mult: 40
  hidden_mult: 1

obsgym/CanonicalRotatedEstimate-v0:
  n_timesteps: 6000000
  learning_rate: 0.001
  lr_schedule: cosine
  batch_size: 32
  n_train_episodes: 4096
  eval_freq: 300000
  n_eval_episodes: 256
  patience: 20
  in_mult: 5
  out_mult: 40
  hidden_mult: 1
