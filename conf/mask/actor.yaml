# One mask trained by the actor loss; the critics see it detached (-A).
mode: actor
temperature: 1.0   # alpha = sigmoid(temperature * phi), > 0
init: 0.0          # initial phi (alpha = 0.5)
lr: null           # null: the lr of the optimizer that steps the mask (critic for critic/shared, actor for actor)
