# TorchRL's CSVLogger: one CSV per scalar under the run directory.
backend: csv
