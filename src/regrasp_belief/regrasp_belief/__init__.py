"""Particle filter over the object's 6-D pose with the tactile (contact and no-contact) observation model."""
