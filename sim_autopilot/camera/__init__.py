"""The UAV's downward camera: scene, renderer, the camera bound to the world, and its stream."""
