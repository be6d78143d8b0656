# TensorBoard through TorchRL's TensorboardLogger: event files in <run dir>/tensorboard/<run name>/
# (one directory per seed of a batch); `tensorboard --logdir outputs` shows every run below it.
backend: tensorboard
