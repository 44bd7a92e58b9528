"""The GPU server's segmentation service: Grounding DINO boxes, SAM 2 masks (`remote`)."""
