# No input mask: the "Full" baseline (-D) with distractors, the oracle (-O) with distractors=none.
mode: none
