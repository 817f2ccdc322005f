"""The documentation: the site builds without a warning, and every repository path it names exists.

(a) ``mkdocs build --strict`` into a temporary folder: a broken link between pages, a page left out of
    the navigation, or a generator (docs/gen_reference.py) that no longer matches the code fails it.
    Without mkdocs installed the test skips, except under CI=true, where it fails: CI installs the
    ``test`` extra, which has mkdocs.
(b) Every repository path named in README.md, hw/README.md and docs/**/*.md exists. What counts as a
    repository path, deliberately:

    * the target of a relative Markdown link, ``[text](target)`` (no ``scheme:``, not ``#anchor``),
      resolved against the file's own folder (a page docs/gen_reference.py generates counts as there);
    * a word inside an inline code span (`` `...` ``) whose first component is one of the
      repository's top-level folders (``ROOTS``: bbw_sim/, docs/, hw/, tools/, tests/, config/,
      scenarios/) or which is one of its top-level files (``TOP_FILES``), resolved against the
      repository; a glob (``*``) must match at least one path.

    Not checked, because they are no repository paths: fenced code blocks (commands, sample output,
    folders a run writes), words starting elsewhere (``runs/t1/trial.csv``, ``LAB/config/rig.yaml``,
    ``~/.cache/...``), bare file names (``controller.yaml`` is a file of whichever config folder is
    in use) and dotted Python names. CHANGELOG.md is history: it names paths as they were then.
"""

from __future__ import annotations

import glob
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
ROOTS = ("bbw_sim", "docs", "hw", "tools", "tests", "config", "scenarios")
TOP_FILES = ("README.md", "CHANGELOG.md", "mkdocs.yml", "pyproject.toml", "Makefile", ".gitignore")

#: Named on docs/architecture.md, created by the restructure that lands in parallel (see the docstring).
#: The pages docs/gen_reference.py writes at build time (they exist only in the built site).
GENERATED = frozenset(
    REPO / "docs" / m
    for m in re.findall(
        r'mkdocs_gen_files\.open\("([^"]+)", "w"\)', (REPO / "docs" / "gen_reference.py").read_text(encoding="utf-8")
    )
)

FENCE = re.compile(r"^(```|~~~).*?^\1[^\n]*$", re.S | re.M)
CODE_SPAN = re.compile(r"(`+)(.+?)\1", re.S)
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def doc_files() -> list[Path]:
    return [REPO / "README.md", REPO / "hw" / "README.md", *sorted((REPO / "docs").rglob("*.md"))]


def named_paths(text: str, where: Path) -> list[tuple[str, Path]]:
    """(as written, resolved path) of every repository path ``text`` names (the rules above)."""
    text = FENCE.sub("", text)
    text = re.sub(r"\{%.*?%\}", "", text, flags=re.S)  # include-markdown directives: their own paths
    out: list[tuple[str, Path]] = []
    for m in LINK.finditer(CODE_SPAN.sub("", text)):
        target = m.group(1)
        if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", target) or target.startswith(("#", "mailto")):
            continue
        target = target.split("#")[0]
        if target:
            out.append((target, (where.parent / target)))
    for m in CODE_SPAN.finditer(text):
        for word in m.group(2).split():
            word = word.strip("'\"(),;:")
            first = word.split("/")[0]
            if (first in ROOTS and "/" in word) or word in TOP_FILES:
                out.append((word, REPO / word))
    return out


def missing_paths(text: str, where: Path) -> list[str]:
    """The named paths of ``text`` that do not exist (globs: that match nothing)."""
    bad = []
    for written, path in named_paths(text, where):
        if "*" in written:
            if not glob.glob(str(path)):
                bad.append(written)
        elif not path.exists() and Path(os.path.normpath(path)) not in GENERATED:
            bad.append(written)
    return bad


def test_every_named_path_exists():
    problems = []
    for f in doc_files():
        for written in missing_paths(f.read_text(encoding="utf-8"), f):
            problems.append(f"{f.relative_to(REPO)}: `{written}` does not exist")
    assert not problems, "\n".join(problems)


def test_a_made_up_path_is_found():
    """The check catches what it is for: a made-up path in a code span and in a link, and nothing
    that is not a repository path."""
    text = (
        "Run `bbw_sim/run/no_such_module.py`, read [the guide](guides/no-such-page.md), and\n"
        "`tools/ci-bus run -- CMD` and [trial](guides/trial.md) exist.\n"
        "Not paths: `runs/t1/trial.csv`, `LAB/config/rig.yaml`, `controller.yaml`, `N*m/s`, [web](https://x.org/a).\n"
        "```sh\nbbw_sim/fenced/ignored.py\n```\n"
    )
    assert missing_paths(text, REPO / "docs" / "index.md") == [
        "guides/no-such-page.md",
        "bbw_sim/run/no_such_module.py",
    ]


def test_generated_pages_are_known():
    assert {p.relative_to(REPO).as_posix() for p in GENERATED} == {
        "docs/reference/configuration.md",
        "docs/reference/cli.md",
        "docs/reference/log-format.md",
    }


def test_mkdocs_build_strict(tmp_path):
    try:
        import material  # noqa: F401
        import mkdocs  # noqa: F401
        import mkdocs_gen_files  # noqa: F401
        import mkdocs_include_markdown_plugin  # noqa: F401
    except ImportError as exc:
        from conftest import _skip_or_fail  # under CI (CI=1, true or yes) a required part fails, never skips

        _skip_or_fail(f"mkdocs or a plugin is not installed ({exc}): pip install -e '.[test]'")
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])),
        "NO_MKDOCS_2_WARNING": "1",
        "DISABLE_MKDOCS_2_WARNING": "true",
    }
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "mkdocs",
            "build",
            "--strict",
            "--config-file",
            str(REPO / "mkdocs.yml"),
            "--site-dir",
            str(tmp_path / "site"),
        ],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert p.returncode == 0, f"mkdocs build --strict failed:\n{p.stdout}\n{p.stderr}"
    site = tmp_path / "site"
    for page in (
        "reference/configuration/index.html",
        "reference/cli/index.html",
        "reference/log-format/index.html",
        "rig-builder/index.html",
        "changelog/index.html",
    ):
        assert (site / page).is_file(), page
    # the generated pages hold what they are generated from
    config_page = (site / "reference/configuration/index.html").read_text(encoding="utf-8")
    assert "max_torque_nm" in config_page and "lever_arm_m" in config_page
    log_page = (site / "reference/log-format/index.html").read_text(encoding="utf-8")
    assert "pedal_stroke_m" in log_page and "generated: log columns" not in log_page
    assert "bbw-sim study" in (site / "reference/cli/index.html").read_text(encoding="utf-8")
    assert shutil.which("true")  # the build ran in a subprocess: nothing of it is left in this one
