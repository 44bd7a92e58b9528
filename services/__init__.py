"""torc services: one sub-package per process (sim, perception, grasp, motion, planner, ...)."""
