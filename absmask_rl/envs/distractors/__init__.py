"""Task-irrelevant distractors appended to the observation: :mod:`~.family` (what a family is and
the rules on its options, torch-free, with every built-in kind's one declaration),
:mod:`~.kinds` (the generative process of each kind) and :mod:`~.transform` (the TorchRL
transforms that append the kinds' inputs, mix them and couple them to the reward)."""
