"""Box-aware augmentation: the presets and pipelines, the :class:`~.augmenter.Augmenter` that keeps every
box valid, and augmented copies of a dataset."""
