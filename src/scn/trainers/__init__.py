"""Trainers (ES, PPO, ACKTR): pure jitted learners plus collectors."""
