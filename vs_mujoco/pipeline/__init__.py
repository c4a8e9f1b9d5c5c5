"""The pipeline: the stages of a scene's task chained into a run (estimate, plan, servo).
"""
