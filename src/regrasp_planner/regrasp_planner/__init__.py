"""Hierarchical PRM + A* planner for the 21-DoF arm+hand with the tactile information-gain cost."""
