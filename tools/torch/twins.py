"""cfra's PyTorch twins (`cfra.torch.models`, python/cfra/torch/models) imported straight from the source
tree, without the built package: `from twins import models` in the scripts of this folder.
"""

import importlib.util
import os
import sys

MODELS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "python", "cfra", "torch", "models")


def _load():
    spec = importlib.util.spec_from_file_location(
        "cfra_twins", os.path.join(MODELS, "__init__.py"), submodule_search_locations=[MODELS]
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules["cfra_twins"] = module
    spec.loader.exec_module(module)
    return module


models = _load()
