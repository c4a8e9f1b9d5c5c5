"""Visual servoing: the IBVS law and the joint command, the tracked reference, the servo loop, the
per-frame evaluation against ground truth, the run's record and its signal handling.
"""
