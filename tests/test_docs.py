"""The documentation: self-contained (no reference outside the repository), and the mkdocs site builds.

- No tracked file points at the team's private notes or the papers' texts outside the repository: what
  the code needs from them is in `docs/` (`docs/model-readings.md`, `docs/statics-model.md`, ...).
- Every public module of `cdpr_jax` has a `::: module` block in `docs/api/*.md`, and every TOML example in
  `docs/*.md` is valid TOML.
- `mkdocs build --strict` (warnings are errors: broken links, unresolved cross-references, docstring
  problems) succeeds into a temporary directory. mkdocs and mkdocstrings-python are in the `test` extra;
  the test is skipped only where they are not installed.
"""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# spelled in pieces, so that this file does not match itself
FORBIDDEN = ("../" + "shared", "shared" + "/seeds", "MODEL" + "_NOTES")
BUILD_LIMIT_S = 30.0


def _tracked_files() -> list[Path]:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    out = subprocess.run(
        ["git", "ls-files", "-z"], cwd=ROOT, check=True, capture_output=True
    ).stdout.decode()
    return [ROOT / p for p in out.split("\0") if p]


def test_no_reference_outside_the_repository():
    hits = []
    for path in _tracked_files():
        if not path.is_file():  # deleted in the work tree, or a submodule
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue  # binary
        for n, line in enumerate(text.splitlines(), 1):
            for word in FORBIDDEN:
                if word in line:
                    hits.append(f"{path.relative_to(ROOT)}:{n}: {word!r}")
    assert not hits, (
        "files point outside the repository (move what they need into docs/ and cite docs/):\n"
        + "\n".join(hits)
    )


def _public_modules() -> set[str]:
    pkg = ROOT / "cdpr_jax"
    mods = set()
    for f in pkg.rglob("*.py"):
        parts = f.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if any(p.startswith("_") for p in parts) or "cli" in parts:
            continue  # private, `python -m cdpr_jax`, and the command line (documented in README.md)
        mods.add(".".join(parts))
    return mods


def test_every_public_module_has_an_api_page():
    documented = set()
    for page in (ROOT / "docs" / "api").glob("*.md"):
        documented |= set(re.findall(r"^::: *([\w.]+)", page.read_text(encoding="utf-8"), re.M))
    missing = sorted(_public_modules() - documented)
    assert not missing, f"modules without a `::: module` block in docs/api/*.md: {missing}"
    unknown = sorted(documented - _public_modules())
    assert not unknown, f"docs/api/*.md documents modules that do not exist: {unknown}"


def test_api_index_lists_every_export():
    """`docs/api/index.md` names every `cdpr_jax.<name>` of `cdpr_jax._EXPORTS` (read without importing)."""
    tree = ast.parse((ROOT / "cdpr_jax" / "__init__.py").read_text(encoding="utf-8"))
    exports = next(
        ast.literal_eval(node.value)
        for node in tree.body
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", None) == "_EXPORTS"
    )
    page = (ROOT / "docs" / "api" / "index.md").read_text(encoding="utf-8")
    missing = sorted(n for names in exports.values() for n in names if f"`{n}`" not in page)
    assert not missing, f"add to the table of docs/api/index.md: {missing}"


def test_toml_examples_parse():
    blocks = [
        (page.name, block)
        for page in sorted((ROOT / "docs").glob("*.md"))
        for block in re.findall(r"^```toml\n(.*?)^```", page.read_text(encoding="utf-8"), re.M | re.S)
    ]
    assert blocks
    for name, block in blocks:
        try:
            tomllib.loads(block)
        except tomllib.TOMLDecodeError as e:
            pytest.fail(f"{name}: a TOML example does not parse: {e}\n{block}")


def test_mkdocs_builds_strict(tmp_path: Path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings_handlers.python")
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    took = time.perf_counter() - t0
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stdout}\n{proc.stderr}"
    print(f"\nmkdocs build --strict: {took:.1f} s")
    assert (tmp_path / "site" / "api" / "statics" / "index.html").is_file()
    assert took < BUILD_LIMIT_S, f"the docs build took {took:.1f} s (limit {BUILD_LIMIT_S} s)"


def test_cli_page_is_the_parsers():
    """`docs/cli.md` is what the parsers print (regenerate with `python -m cdpr_jax.cli.reference >
    docs/cli.md`): every subcommand is documented with its current options."""
    from cdpr_jax.cli import HANDLERS
    from cdpr_jax.cli.reference import markdown

    page = (ROOT / "docs" / "cli.md").read_text()
    for name in HANDLERS:
        assert f"## `cdpr-jax {name}`" in page, name
    assert page == markdown(), "docs/cli.md is stale: python -m cdpr_jax.cli.reference > docs/cli.md"


ENTRY_MODULES = {
    "cdpr_jax.accuracy.search": ("pose_accuracy", "worst_case_batch"),
    "cdpr_jax.accuracy.maps": (
        "box_grid", "plane_grid", "frame_bounds", "statics_map", "worst_case_map", "map_estimate",
        "summarise_map",
    ),
    "cdpr_jax.batch": (
        "inverse_batch", "direct_batch", "evaluate_batch", "compensate_batch", "robust_compensate_batch",
    ),
    "cdpr_jax.beyond.design": ("optimise", "objective"),
    "cdpr_jax.uncertainty.box": ("modulus_box", "make_box"),
}
"""Module-level entry points a user calls, beside the functions of `cdpr_jax._EXPORTS`."""


def _entry_points() -> dict[str, object]:
    import importlib
    import inspect

    import cdpr_jax

    out = {}
    for names in cdpr_jax._EXPORTS.values():
        for n in names:
            obj = getattr(cdpr_jax, n)
            if inspect.isfunction(obj):
                out[f"cdpr_jax.{n}"] = obj
    for mod, names in ENTRY_MODULES.items():
        m = importlib.import_module(mod)
        for n in names:
            out[f"{mod}.{n}"] = getattr(m, n)
    return out


def _sections(doc: str) -> dict[str, list[str]]:
    """`{"Parameters": [names...], "Returns": [...]}` of a docstring written as
    `Parameters:` / `Returns:` then a blank line and a Markdown list (`- \\`name\\`: text`, several names
    as `- \\`a\\`, \\`b\\`: text`); `Parameters: none.` for a function without parameters."""
    lines = doc.splitlines()
    found: dict[str, list[str]] = {}
    current = None
    for line in lines:
        s = line.strip()
        head = re.match(r"^(Parameters|Returns):(.*)$", s)
        if head:
            current = head.group(1)
            found[current] = []
            if head.group(2).strip() not in ("", "none."):
                found[current].append(f"<text on the heading line: {head.group(2).strip()!r}>")
            continue
        if current is None:
            continue
        item = re.match(r"^- (`[^:]*`):", s)
        if current == "Parameters" and item:
            found[current] += re.findall(r"`(\*{0,2}\w+)`", item.group(1))
        elif current == "Returns" and s.startswith("- "):
            found[current].append(s[2:].split(":")[0])
        elif s and not line.startswith(" ") and not line.startswith("\t") and not s.startswith("- "):
            current = None  # a paragraph after the list ends the section
    return found


def test_entry_points_document_parameters_and_returns():
    """Every entry point (functions of `cdpr_jax._EXPORTS` and `ENTRY_MODULES`) has a `Parameters:` and a
    `Returns:` section, and its Parameters name exactly the parameters of its signature (`self`,
    `*args` and `**kwargs` may be left out)."""
    import inspect

    problems = []
    for qual, fn in _entry_points().items():
        doc = inspect.getdoc(fn) or ""
        sec = _sections(doc)
        if "Parameters" not in sec:
            problems.append(f"{qual}: no `Parameters:` section")
        if "Returns" not in sec:
            problems.append(f"{qual}: no `Returns:` section")
        elif not sec["Returns"]:
            problems.append(f"{qual}: `Returns:` lists nothing")
        if "Parameters" not in sec:
            continue
        params = inspect.signature(fn).parameters
        var = {n for n, p in params.items() if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}
        named = [n.lstrip("*") for n in sec["Parameters"]]
        bad = [n for n in sec["Parameters"] if n.startswith("<")]
        if bad:
            problems.append(f"{qual}: {bad[0]} (put the parameters in a list below the heading)")
        unknown = [n for n in named if not n.startswith("<") and n not in params]
        missing = [n for n in params if n not in named and n not in var and n != "self"]
        if unknown:
            problems.append(f"{qual}: Parameters names {unknown}, not in its signature")
        if missing:
            problems.append(f"{qual}: Parameters misses {missing}")
    assert not problems, "entry-point docstrings:\n" + "\n".join(problems)


def test_sections_parser():
    doc = (
        "Intro.\n\nParameters:\n\n- `robot`: the robot,\n  more.\n- `rtol`, `atol`: tolerances.\n\n"
        "Returns:\n\n- `Thing`: fields.\n\nA closing paragraph with `x`: no item.\n"
    )
    assert _sections(doc) == {"Parameters": ["robot", "rtol", "atol"], "Returns": ["`Thing`"]}
    returns = _sections("Returns:\n\n- `Calibration` (host numpy): x.")["Returns"]
    assert returns == ["`Calibration` (host numpy)"]
    assert _sections("Parameters: none.\n\nReturns:\n\n- `list`: x.") == {
        "Parameters": [], "Returns": ["`list`"]}
    assert "Returns" not in _sections("Parameters:\n\n- `a`: x.")
