"""Running (layer 7): an arm to its filter (build), the executors, experiment plans, behaviour-cloning training, the Gymnasium environment and wrapper."""
