# @package _global_
# DBC for states (SAC): DeepMDP's encoder and models plus the bisimulation loss.
defaults:
  - override /mask: none
  - override /aux: dbc
