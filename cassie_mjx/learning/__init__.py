"""Learning: PPO (``ppo``), a run's config (``config``), checkpoints and exported policies
(``checkpoints``), one training run (``run``), curricula (``curriculum``), behaviour cloning
(``distill``) and learning curves (``curves``).
"""
