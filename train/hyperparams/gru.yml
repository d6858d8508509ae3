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
