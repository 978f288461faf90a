"""Dataset tools: VOC/YOLO/COCO readers and writers, validation, stats, split, augmentation, synthesis."""
