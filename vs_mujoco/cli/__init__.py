"""Command-line interface: ``vs-mujoco <stage> SCENE --out DIR``.

Each subcommand runs one stage of the pipeline and writes JSON beside its pictures (schemas in
the documentation). Exit status: 0 success, 1 a run that ended without success, 2 bad input.
Outputs are written to a temporary folder and moved into place only when complete; a folder
that holds anything vs-mujoco did not write is never touched (:mod:`vs_mujoco.outputs.outdir`).
SIGINT/SIGTERM end a command with 128 + the signal number (:mod:`vs_mujoco.servo.signals`).
"""
