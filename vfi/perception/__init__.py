"""Perception: pure functions of images and calibration data (no simulator)."""
