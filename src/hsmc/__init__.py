"""hsmc: multi-model hybrid sliding mode control for robot manipulators."""
