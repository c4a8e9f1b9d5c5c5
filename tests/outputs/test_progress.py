"""Progress: a bar on a terminal only; plain lines, without carriage returns, in a log."""

import io

from vs_mujoco.outputs.progress import PlainProgress, progress_bar


def test_plain_lines_in_a_log():
    s = io.StringIO()
    bar = progress_bar(10, "sweep easy spheres", "scenes", stream=s)
    assert isinstance(bar, PlainProgress)
    bar.every_s = 0.0  # a line per update
    for _ in range(3):
        bar.update()
    bar.close()
    out = s.getvalue()
    assert "\r" not in out
    assert out.splitlines() == [f"sweep easy spheres: {k}/10 scenes ({10 * k} %), 0 s"
                                for k in (1, 2, 3)]


def test_lines_at_most_every_period_and_the_last():
    s = io.StringIO()
    bar = PlainProgress(100, "run", "rows", stream=s, every_s=3600.0)
    for _ in range(100):
        bar.update()
    assert s.getvalue() == ""
    bar.close()
    assert s.getvalue().splitlines() == ["run: 100/100 rows (100 %), 0 s"]


def test_a_terminal_gets_a_bar():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    bar = progress_bar(5, "run", "rows", stream=Tty())
    assert type(bar).__name__ == "tqdm"
    bar.close()
