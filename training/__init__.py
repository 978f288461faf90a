"""The small landmark detector: model, losses, training loop, evaluation, checkpoints."""
