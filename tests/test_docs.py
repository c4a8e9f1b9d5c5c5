"""The documentation keeps up with the code: every command and flag of ``vs-mujoco`` is on the
command-line page, every scene-file field the loader accepts is on the scene-format page, every
module has an API page, and the project's own words never speak of how it was made."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from vs_mujoco.cli.main import build_parser
from vs_mujoco.scene import fields as scene_fields
from vs_mujoco.scene.loader import load_scene

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _code_spans(page: Path) -> set[str]:
    """Every `code span` of a Markdown page, and each word-like token inside one."""
    spans = set(re.findall(r"`([^`\n]+)`", page.read_text()))
    tokens = {t for s in spans for t in re.findall(r"--?[\w-]+|[\w.-]+", s)}
    return spans | tokens


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def test_every_command_and_flag_is_on_the_cli_page():
    spans = _code_spans(DOCS / "guide" / "cli.md")
    missing = []
    for name, sp in _subcommands().items():
        if name not in spans:
            missing.append(name)
        for action in sp._actions:
            missing += [f"{name} {o}" for o in action.option_strings
                        if o.startswith("--") and o != "--help" and o not in spans]
    assert not missing, f"not on docs/guide/cli.md: {missing}"


def test_the_cli_page_checker_sees_a_missing_flag(tmp_path):
    page = tmp_path / "cli.md"
    page.write_text("`run` takes `--no-video`.\n")
    spans = _code_spans(page)
    assert "--no-video" in spans and "run" in spans and "--quiet" not in spans


def _accepted_fields(monkeypatch) -> dict[str, set[str]]:
    """Where -> the keys the loader accepts there, read from the loader's own checks while it
    loads every scene file of the repository."""
    seen: dict[str, set[str]] = {}
    original = scene_fields.FieldReader.no_unknown

    def spy(self, t, allowed, where):
        key = re.sub(r"\[\d+\]", "[]", where)
        seen.setdefault(key, set()).update(allowed)
        return original(self, t, allowed, where)

    monkeypatch.setattr(scene_fields.FieldReader, "no_unknown", spy)
    files = sorted((ROOT / "scenes").glob("*.toml")) + sorted((ROOT / "tests" / "data")
                                                               .glob("*.toml"))
    for f in files:
        load_scene(f)
    return seen


def test_every_scene_field_is_on_the_scene_format_page(monkeypatch):
    spans = _code_spans(DOCS / "guide" / "scene-format.md")
    seen = _accepted_fields(monkeypatch)
    assert "" in seen and "camera" in seen, f"the loader's checks were not seen: {sorted(seen)}"
    missing = sorted(f"{where}.{k}" if where else k
                     for where, keys in seen.items() for k in keys if k not in spans)
    assert not missing, f"not on docs/guide/scene-format.md: {missing}"


def test_every_module_has_an_api_page():
    pages = "\n".join(p.read_text() for p in (DOCS / "api").glob("*.md"))
    documented = set(re.findall(r"^::: (vs_mujoco[\w.]*)", pages, flags=re.M))
    modules = set()
    for p in (ROOT / "vs_mujoco").rglob("*.py"):
        parts = list(p.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        if parts[-1] == "__main__":
            continue
        modules.add(".".join(parts))
    missing = sorted(modules - documented - {"vs_mujoco"})
    assert not missing, f"modules without an API page entry (docs/api/*.md): {missing}"


#: words about how the project was made, which the project's text never uses
MAKING = re.compile(r"\b(sessions?|helpers?|subagents?|issue \d+|issue #\d+)\b", re.I)


@pytest.mark.parametrize("tree", ["README.md", "CHANGELOG.md", "docs", "vs_mujoco", "scripts",
                                  "examples"])
def test_the_project_speaks_of_the_project_alone(tree):
    """Allowed: "helper" as a word for a function that helps ("a test helper") is not used
    either, to keep the rule simple."""
    root = ROOT / tree
    files = [root] if root.is_file() else [p for p in root.rglob("*")
                                            if p.suffix in (".md", ".py", ".txt", ".toml")]
    hits = [f"{p.relative_to(ROOT)}:{i}: {line.strip()}" for p in files
            for i, line in enumerate(p.read_text().splitlines(), 1) if MAKING.search(line)]
    assert not hits, "\n".join(hits[:20])
