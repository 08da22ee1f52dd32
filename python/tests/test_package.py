"""The package itself: every public name of the native module has a type stub and a docstring, and the
stubs name nothing the module lacks."""

import ast
from pathlib import Path

import cfra
from cfra import _native

STUB = Path(cfra.__file__).with_name("_native.pyi")


def stub_names():
    tree = ast.parse(STUB.read_text())
    names = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
    return names - {"PathLike", "FloatArray", "Rects"}


def test_stubs_cover_the_native_module():
    public = {n for n in dir(_native) if not n.startswith("_")} | {"__version__"}
    assert stub_names() == public


def test_everything_public_is_documented():
    for name in cfra.__all__:
        obj = getattr(cfra, name)
        if callable(obj):
            assert obj.__doc__, name
    assert cfra.__doc__ and cfra.datasets.__doc__


def test_the_package_names_its_build():
    assert cfra.__version__ and cfra.build.startswith(cfra.__version__)
    assert cfra.protocols()[0] == "grconvnet"
    assert cfra.protocol_choices("compat") == cfra.protocol_choices("grconvnet")
    rgd = cfra.protocol_choices("rgd")
    assert rgd["name"] == "rgd" and rgd["peak_min_distance"] == 20
