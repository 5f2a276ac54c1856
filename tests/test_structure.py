"""Structure guard: small modules and functions, and a ``datagen/`` whose top level stays readable.

Static and bpy-free: every ``.py`` file of ``datagen/``, ``pipeline/``, ``demo/`` and ``addon/`` is
parsed with :mod:`ast` (nothing is imported). The rules:

* ``datagen/`` has at most :data:`MAX_DATAGEN_ENTRIES` top-level entries (``__pycache__`` ignored);
* no module is over :data:`MAX_MODULE_LINES` lines;
* a function (methods and nested functions included) over :data:`MAX_FUNCTION_LINES` lines
  (``end_lineno - lineno + 1``, decorators not counted) is allowed only where splitting it would
  hurt, and then says so: the line directly above its ``def`` (above its decorators, if any) is a
  comment ``# long function: <reason>`` with a reason of at least :data:`MIN_REASON_WORDS` words.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: Packages whose modules are checked.
PACKAGES = ("datagen", "pipeline", "demo", "addon")
MAX_DATAGEN_ENTRIES = 10
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80
LONG_FUNCTION_MARK = "# long function: "
MIN_REASON_WORDS = 3


def _modules() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py") if "__pycache__" not in p.parts)


def _justified(lines: list[str], first_line: int) -> bool:
    """True when the line above 1-based line ``first_line`` is ``# long function: <a few words>``."""
    if first_line < 2:
        return False
    above = lines[first_line - 2].strip()
    if not above.startswith(LONG_FUNCTION_MARK):
        return False
    return len(re.findall(r"\w+", above[len(LONG_FUNCTION_MARK):])) >= MIN_REASON_WORDS


def long_functions(source: str, filename: str = "<string>",
                   limit: int = MAX_FUNCTION_LINES) -> list[tuple[str, int, str, int, bool]]:
    """``(filename, line, name, lines, justified)`` of every function in ``source`` over ``limit`` lines."""
    lines = source.splitlines()
    found = []
    for node in ast.walk(ast.parse(source, filename)):
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        length = node.end_lineno - node.lineno + 1
        if length > limit:
            first = node.decorator_list[0].lineno if node.decorator_list else node.lineno
            found.append((filename, node.lineno, node.name, length, _justified(lines, first)))
    return sorted(found, key=lambda f: f[:2])


def unjustified_long_functions(paths: list[Path]) -> list[str]:
    """``file:line name (N lines)`` of each long function in ``paths`` without a ``# long function:`` comment."""
    bad = []
    for path in paths:
        rel = path.relative_to(ROOT).as_posix()
        for file, line, name, length, ok in long_functions(path.read_text(encoding="utf-8"), rel):
            if not ok:
                bad.append(f"{file}:{line} {name} ({length} lines)")
    return bad


def test_datagen_top_level_is_small() -> None:
    entries = sorted(p.name for p in (ROOT / "datagen").iterdir() if p.name != "__pycache__")
    assert len(entries) <= MAX_DATAGEN_ENTRIES, (
        f"datagen/ has {len(entries)} top-level entries (at most {MAX_DATAGEN_ENTRIES}): {entries}")


def test_no_module_is_over_the_line_limit() -> None:
    too_long = []
    for path in _modules():
        n = len(path.read_text(encoding="utf-8").splitlines())
        if n > MAX_MODULE_LINES:
            too_long.append(f"{path.relative_to(ROOT).as_posix()} ({n} lines)")
    assert not too_long, f"modules over {MAX_MODULE_LINES} lines: " + ", ".join(too_long)


def test_long_functions_say_why() -> None:
    bad = unjustified_long_functions(_modules())
    assert not bad, (f"functions over {MAX_FUNCTION_LINES} lines: split them, or put a comment line "
                     f"'{LONG_FUNCTION_MARK}<why splitting would hurt>' directly above the def (above its "
                     "decorators):\n  " + "\n  ".join(bad))


def _synthetic(comment: str = "", decorator: str = "") -> str:
    body = "".join(f"        x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES))
    short = "def short():\n    return 1\n"
    return f"import functools\n\n{short}\n\nclass C:\n{comment}{decorator}    def long(self):\n{body}"


def test_checker_finds_and_accepts_a_synthetic_long_function() -> None:
    """The guard cannot pass vacuously: it sees a long method and honours (only) a proper comment."""
    bare = long_functions(_synthetic(), "fake.py")
    assert bare == [("fake.py", 8, "long", MAX_FUNCTION_LINES + 1, False)]
    assert long_functions(_synthetic(), "fake.py", limit=MAX_FUNCTION_LINES + 1) == []
    mark = f"    {LONG_FUNCTION_MARK}one straight-line recipe, reads top to bottom\n"
    assert long_functions(_synthetic(mark), "fake.py")[0][4]
    # decorators are not counted and the comment goes above them
    decorated = long_functions(_synthetic(mark, "    @functools.cache\n"), "fake.py")
    assert decorated == [("fake.py", 10, "long", MAX_FUNCTION_LINES + 1, True)]
    assert not long_functions(_synthetic("", "    @functools.cache\n" + mark), "fake.py")[0][4]
    # a comment without a real reason, or not directly above, does not count
    assert not long_functions(_synthetic(f"    {LONG_FUNCTION_MARK}long\n"), "fake.py")[0][4]
    assert not long_functions(_synthetic(mark + "\n"), "fake.py")[0][4]
    inner_body = "".join(f"        y{i} = {i}\n" for i in range(85))
    nested = "def outer():\n    def inner():\n" + inner_body + "    return inner\n"
    assert [(f[2], f[4]) for f in long_functions(nested)] == [("outer", False), ("inner", False)]
