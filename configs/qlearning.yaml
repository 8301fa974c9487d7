# Tabular Q-learning as in the paper (Algorithm 1, Fig. 4): pitch in 20 bins over +-10 deg,
# the 10 wheel velocities, penalty -100, gamma 0.999, 1500 episodes of at most 2000
# iterations, in the world the authors' experiments ran in.
#   .venv/bin/python -m replication train --config configs/qlearning.yaml
kind: qlearning
agent:
  alpha: 0.8          # the paper runs 0.7, 0.65 and 0.8
  gamma: 0.999
scenario: gazebo
overrides: {}         # scenario fields by name, e.g. {max_iterations: 200}
episodes: 1500
seed: 0
# output: build/train/qlearning/seed-0   (the default: build/train/<file stem>/seed-<seed>)
