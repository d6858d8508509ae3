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
