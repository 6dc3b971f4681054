"""The type stub bindings/havis.pyi against the extension module it describes.

Design: the stub is written by hand beside the pyo3 code, so nothing but this test notices
when the two part. It reads the stub with `ast` (no type checker needed) and checks, in both
directions: every public name of the module is declared in the stub, and every runtime name
the stub declares (functions, classes that are not `TypedDict`s, annotated constants) exists
in the module; the same for the public methods and properties of each class; a function's
parameter names equal the module's (`inspect.signature`, which pyo3 fills from its
`#[pyo3(signature)]`); and the `Mode` literal equals `havis.MODES`, the names of
`Mode::ALL` in the core. Type-only names (aliases such as `Mode`, `TypedDict` results) are
not looked for in the module.
"""

import ast
import inspect
from pathlib import Path

import pytest

import havis

STUB = Path(__file__).resolve().parents[2] / "bindings" / "havis.pyi"


def _stub_tree():
    return ast.parse(STUB.read_text(), filename=str(STUB))


def _is_typeddict(node):
    return isinstance(node, ast.ClassDef) and any(
        isinstance(b, ast.Name) and b.id == "TypedDict" for b in node.bases
    )


def _runtime_names(tree):
    """name -> node for what the stub says exists at run time."""
    out = {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            out[node.name] = node
        elif isinstance(node, ast.ClassDef) and not _is_typeddict(node):
            out[node.name] = node
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            out[node.target.id] = node
    return out


def _public(name):
    return not name.startswith("_")


def _module_public_names():
    """Public names of the module, less submodules (the extension itself, `havis.havis`, when
    maturin installs it inside the package)."""
    return {n for n in dir(havis) if _public(n) and not inspect.ismodule(getattr(havis, n))}


def test_every_public_module_name_is_in_the_stub():
    declared = set(_runtime_names(_stub_tree()))
    missing = sorted(_module_public_names() - declared)
    assert not missing, f"in the module but not in {STUB.name}: {missing}"


def test_every_runtime_name_of_the_stub_is_in_the_module():
    declared = set(_runtime_names(_stub_tree()))
    absent = sorted(n for n in declared if not hasattr(havis, n))
    assert not absent, f"declared in {STUB.name} but not in the module: {absent}"


def _class_members(node):
    names = set()
    for item in node.body:
        if isinstance(item, ast.FunctionDef) and (_public(item.name) or item.name == "__init__"):
            names.add(item.name)
    return names


@pytest.mark.parametrize(
    "cls", [n.name for n in _stub_tree().body if isinstance(n, ast.ClassDef) and not _is_typeddict(n)]
)
def test_class_members_match(cls):
    node = _runtime_names(_stub_tree())[cls]
    declared = _class_members(node) - {"__init__"}
    runtime = {n for n in dir(getattr(havis, cls)) if _public(n)}
    assert sorted(runtime - declared) == [], f"havis.{cls}: public members missing from the stub"
    assert sorted(declared - runtime) == [], f"havis.{cls}: stub members the class does not have"


def _stub_params(fn):
    a = fn.args
    return [p.arg for p in a.posonlyargs + a.args + a.kwonlyargs]


@pytest.mark.parametrize(
    "name", [n.name for n in _stub_tree().body if isinstance(n, ast.FunctionDef)]
)
def test_function_parameters_match(name):
    fn = _runtime_names(_stub_tree())[name]
    try:
        sig = inspect.signature(getattr(havis, name))
    except (ValueError, TypeError) as e:  # a builtin without a text signature
        pytest.skip(f"havis.{name} has no inspectable signature: {e}")
    runtime = [p.name for p in sig.parameters.values()]
    assert _stub_params(fn) == runtime, f"havis.{name}: stub parameters differ from the module's"


def test_mode_literal_equals_the_modes_of_the_core():
    tree = _stub_tree()
    lit = next(
        n.value
        for n in tree.body
        if isinstance(n, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "Mode" for t in n.targets)
    )
    assert isinstance(lit, ast.Subscript) and getattr(lit.value, "id", None) == "Literal", "Mode is a Literal"
    names = tuple(ast.literal_eval(e) for e in lit.slice.elts)
    assert isinstance(havis.MODES, tuple)
    assert names == havis.MODES, "bindings/havis.pyi's Mode literal differs from havis.MODES (Mode::ALL)"
