"""Outputs: the files of a run and of the other commands (JSON, figures, video, rerun recording,
HTML and console reports), written into output folders that are never half-written.
"""
