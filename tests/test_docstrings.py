"""Every public name has a numpydoc docstring, and every parameter of a public function or
method is listed in its ``Parameters`` section."""
import ast
import pathlib

import pytest

PACKAGE = pathlib.Path(__file__).resolve().parents[1] / "flexarm_ocp"


def _documented(doc):
    """Parameter names of a numpydoc ``Parameters`` section, or None if there is none."""
    lines = doc.splitlines()
    try:
        start = next(k for k, line in enumerate(lines) if line.strip() == "Parameters")
    except StopIteration:
        return None
    names = set()
    for line in lines[start + 2:]:
        if line.strip() and set(line.strip()) == {"-"}:   # the next section's underline
            break
        if line and not line[0].isspace():               # an entry: "a, b : type"
            names.update(n.strip().lstrip("*") for n in line.split(":")[0].split(","))
    return names


def _public_definitions():
    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text())
        where = path.relative_to(PACKAGE.parent)
        for node in tree.body:
            if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and not node.name.startswith("_"):
                yield f"{where}::{node.name}", node
                if isinstance(node, ast.ClassDef):
                    for m in node.body:
                        if isinstance(m, ast.FunctionDef) and not m.name.startswith("_"):
                            yield f"{where}::{node.name}.{m.name}", m


def _problem(node):
    doc = ast.get_docstring(node)
    if not doc:
        return "no docstring"
    if not isinstance(node, ast.FunctionDef):
        return None
    if any(isinstance(d, ast.Name) and d.id == "property" for d in node.decorator_list):
        return None
    a = node.args
    params = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs if x.arg not in ("self", "cls")]
    if not params:
        return None
    got = _documented(doc)
    if got is None:
        return "no Parameters section"
    missing = [p for p in params if p not in got]
    return f"Parameters lacks {missing}" if missing else None


def test_the_check_finds_what_is_missing():
    bad = ast.parse('def f(a, b):\n    """Sum.\n\n    Parameters\n    ----------\n'
                    '    a : float\n        One.\n    """\n').body[0]
    assert _problem(bad) == "Parameters lacks ['b']"
    assert _problem(ast.parse("def g(x):\n    return x\n").body[0]) == "no docstring"


@pytest.mark.parametrize("layer", sorted(p.name for p in PACKAGE.iterdir()
                                         if (p / "__init__.py").exists()))
def test_public_names_have_numpydoc_docstrings(layer):
    bad = [f"{name}: {why}" for name, node in _public_definitions()
           if name.startswith(f"flexarm_ocp/{layer}/") and (why := _problem(node))]
    assert not bad, "\n".join(bad)


def test_package_modules_have_docstrings():
    bad = [str(p.relative_to(PACKAGE.parent)) for p in sorted(PACKAGE.rglob("*.py"))
           if not ast.get_docstring(ast.parse(p.read_text()))]
    assert not bad, bad
