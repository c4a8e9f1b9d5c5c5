"""Studies over many scenes: comparisons of strategies, random scenes and the hard scene
families, sweeps, the robustness study and the straight-path analysis.
"""
