"""Frames -> ArUco detections -> tag positions in NED, with the attitude at the frame's capture time."""
