# DQN run 2 of the paper (Fig. 7), the authors' notebook's network: 2 x 40 ReLU,
# gamma 0.9, alpha 0.7 (the notebook's; Fig. 7 also shows 0.8), their recipe (alpha-blended
# target, L1 loss, no target network, one minibatch of 100 per episode, replay of 1000
# with 1000 pre-fill steps), 1500 episodes of at most 2000 iterations, in the authors' world.
#   .venv/bin/python -m replication train --config configs/dqn_2x40.yaml
kind: dqn
agent:
  hidden: [40, 40]
  gamma: 0.9
  alpha: 0.7
scenario: gazebo
overrides: {}
episodes: 1500
seed: 0
