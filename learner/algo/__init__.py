"""The learning algorithm: V-trace, the IMPALA/PPO loss, one update, EWC and continual-learning state."""
