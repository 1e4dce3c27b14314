"""Training: the zoo-style train CLI, hyperparameter files, one resumable run."""
