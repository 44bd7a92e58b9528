"""torc services: one sub-package per process (sim, perception, grasp, planner, motion, vlm_gateway)."""
