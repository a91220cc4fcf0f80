"""Shared models of regrasp: robot, objects, SE(3) math, names and conversions."""
