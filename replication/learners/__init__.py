"""The paper's learners: tabular Q-learning (Algorithm 1) and DQN (Algorithm 2, torch).

:mod:`replication.agents` is their public face. Here: what both share
(:mod:`~replication.learners.common`: the config fields and checks, the exploration
schedule, one episode on the loops), :mod:`~replication.learners.qlearning`,
:mod:`~replication.learners.dqn` and the batched network update
(:mod:`~replication.learners.networks`), which takes minibatch arrays and knows no agent.
"""
