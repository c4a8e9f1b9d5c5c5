"""The scene: its settings types (:class:`~vs_mujoco.scene.settings.Scene` and the sections of
the scene file), the target colours, and the TOML loader that validates a scene file.
"""
