"""The built-in algorithms, one module each; importing this package imports every module in
it, and each registers its agent (`agents.base.register_agent`). A new built-in is one more
module here and its configs: nothing else in `agents/` changes."""

import importlib
import pkgutil

for _module in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_module.name}")
