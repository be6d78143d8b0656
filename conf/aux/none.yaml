# No auxiliary loss: the networks read the (masked) observation.
name: none
