"""Dataset tools: readers and writers (VOC, YOLO, COCO), validation, statistics, split, augmentation, synthetic sites."""
