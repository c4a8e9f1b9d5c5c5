"""Perception: the sensor models applied to rendered images, the extraction of ellipses from
images, and the VVS estimate of the camera's displacement.
"""
