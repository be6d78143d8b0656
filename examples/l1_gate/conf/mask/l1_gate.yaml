# The L1-penalised gate of l1_gate.py, chosen with mask=l1_gate (hydra.searchpath=[file://conf]).
_target_: l1_gate.L1Gate   # the Method subclass, by import path (installed or on PYTHONPATH)
mode: l1_gate              # names the method in run directories, records and reports
lam: 1.0e-3
lr: null
