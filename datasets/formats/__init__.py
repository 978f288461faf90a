"""Readers and writers of the dataset formats: VOC, YOLO (with darknet and Label Studio files), COCO, CVAT."""
