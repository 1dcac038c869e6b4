"""Gymnasium environments of a free-flying robot in micro-gravity with payload grasps."""
