# DQN run 1 of the paper (Fig. 6): 2 x 20 ReLU, gamma 0.999, alpha 0.65 (the curve the
# paper singles out; it also runs 0.7 and 0.8), the authors' recipe, 1500 episodes of at
# most 2000 iterations, in the authors' world.
#   .venv/bin/python -m replication train --config configs/dqn_2x20.yaml
kind: dqn
agent:
  hidden: [20, 20]
  gamma: 0.999
  alpha: 0.65
scenario: gazebo
overrides: {}
episodes: 1500
seed: 0
