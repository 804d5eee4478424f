"""The reinforcement-learning baseline: PPO (stable-baselines3) on `experiments.gym`, its evaluation
and the policy driver that lets the study run it as a controller."""
