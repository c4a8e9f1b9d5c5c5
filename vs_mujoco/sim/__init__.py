"""The simulated world: the arm's kinematics (Pinocchio), the MuJoCo model and simulation with
the hand camera, the visual meshes of the external view, and the two views of a scene placed
on the arm.
"""
