# Model-free GRU filter over [y, mask, u]: train/supervised/models.py, keys in
# train/supervised/config.py. n_timesteps counts training sequence steps (every
# episode step through a forward and backward pass). Missing keys take the
# defaults of train/supervised/config.py.
default:
  n_timesteps: 4000000
  learning_rate: 0.002
  batch_size: 32
  n_train_episodes: 1024
  eval_freq: 200000
  n_eval_episodes: 256
  patience: 10
  hidden_size: 64
  num_layers: 1

# Model-free: it has to learn the plant as well; asinh of the scaled measurements
# (squash) keeps outliers from saturating the GRU.
obsgym/OutlierEstimate-v0:
  n_timesteps: 8000000
  learning_rate: 0.002
  lr_schedule: cosine
  batch_size: 32
  n_train_episodes: 1024
  eval_freq: 300000
  n_eval_episodes: 256
  patience: 10
  hidden_size: 64
  num_layers: 1
  squash: true

# In-context estimation, well posed (v1: the random plant in observability canonical form,
# so the state is the noise-free output and its next two predictions, which the data
# identify). Width 256, 24M steps over 16384 fixed training episodes, cosine schedule:
# +1.17 dB over the second half of each episode; width 128 with 48M steps stopped at
# +2.00, and fresh episodes learned no faster. 12.6 minutes alone on
# one core (27 with another training on the other core).
obsgym/RandomPlantEstimate-v1:
  n_timesteps: 24000000
  learning_rate: 0.002
  lr_schedule: cosine
  batch_size: 32
  n_train_episodes: 16384
  fresh_data: false
  eval_freq: 800000
  n_eval_episodes: 256
  patience: 10
  hidden_size: 256
  num_layers: 1

# Multirate sensors: the default budget stops short (+5 to +6.5 dB, still falling). The
# Mismatch recipe (width 128, 32M steps over 16384 fixed training episodes, cosine schedule):
# seed 0 reached +1.38 dB (95% CI +1.24, +1.52) in 362 s of CPU time (one torch thread, one
# BLAS thread).
obsgym/MultirateEstimate-v0:
  n_timesteps: 32000000
  learning_rate: 0.002
  lr_schedule: cosine
  batch_size: 32
  n_train_episodes: 16384
  fresh_data: false
  eval_freq: 800000
  n_eval_episodes: 256
  patience: 10
  hidden_size: 128
  num_layers: 1
# Uncertain model: model-free, so
# it identifies the episode's plant in context from [y, mask, u]. Width 128, 32M steps over
# a fixed set of 16384 training episodes (each seen 10 times; the validation MSE on the
# disjoint validation episodes kept falling to the end), cosine schedule. About 7 minutes
# on one idle core.
obsgym/MismatchEstimate-v0:
  n_timesteps: 32000000
  learning_rate: 0.002
  lr_schedule: cosine
  batch_size: 32
  n_train_episodes: 16384
  fresh_data: false
  eval_freq: 800000
  n_eval_episodes: 256
  patience: 10
  hidden_size: 128
  num_layers: 1

# The same GRU acting in the Gain env. Trained exactly as the Estimate entry
# (same scenario, so the same episodes); at evaluation it drives the env with the gain that
# moves the nominal observer's prior onto its estimate, K = (x_hat - x_prior) e^T / (e^T e),
# clipped by the action box (train.supervised.policy.EstimateGainPolicy).
obsgym/MismatchGain-v0:
  n_timesteps: 32000000
  learning_rate: 0.002
  lr_schedule: cosine
  batch_size: 32
  n_train_episodes: 16384
  fresh_data: false
  eval_freq: 800000
  n_eval_episodes: 256
  patience: 10
  hidden_size: 128
  num_layers: 1

# Unknown noise statistics on a correct model (the Q and R factors are drawn per episode):
# the GRU infers the noise levels in context. The Mismatch recipe (width 128, 32M steps over
# 16384 fixed training episodes, cosine schedule). Seeds 0-2 on the 1000 report episodes (the
# leaderboard): IQM +0.498 dB (95 % CI +0.487, +0.505), +0.127 dB above the Bayes bound of MSE
# dB (bayes_weighted, +0.371) and 0.040 dB below the best implementable estimator (mmae,
# +0.538). Training: 681 s per seed (wall time, one torch thread, one BLAS thread).
obsgym/NoiseShiftEstimate-v0:
  n_timesteps: 32000000
  learning_rate: 0.002
  lr_schedule: cosine
  batch_size: 32
  n_train_episodes: 16384
  fresh_data: false
  eval_freq: 800000
  n_eval_episodes: 256
  patience: 10
  hidden_size: 128
  num_layers: 1

# The KalmanNet paper's canonical pair, model-free (the default recipe). Seeds 0-4 on the 1000
# report episodes (the leaderboard): CanonicalEstimate-v0 IQM +0.852 dB (95 % CI +0.562,
# +1.090; seeds +0.495 to +1.183) against the Kalman filter's +0.012;
# CanonicalRotatedEstimate-v0 +0.836 dB (+0.577, +1.015) against the nominal filter's +8.658.
# The budget is short of convergence: only 1 and 2 of the 5 curves end flat (the last
# validation inside the interval of the one before). About 60 s per seed (wall time, one torch
# thread).
obsgym/CanonicalEstimate-v0:
  n_timesteps: 4000000
  learning_rate: 0.002
  batch_size: 32
  n_train_episodes: 1024
  eval_freq: 200000
  n_eval_episodes: 256
  patience: 10
  hidden_size: 64
  num_layers: 1

obsgym/CanonicalRotatedEstimate-v0:
  n_timesteps: 4000000
  learning_rate: 0.002
  batch_size: 32
  n_train_episodes: 1024
  eval_freq: 200000
  n_eval_episodes: 256
  patience: 10
  hidden_size: 64
  num_layers: 1
