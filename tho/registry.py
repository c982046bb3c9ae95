"""One-level plugin registry: one flat name -> plugin map per kind.

A plugin is a class (or factory) registered with a typed config dataclass::

    @register("temporal", "rope_local", config=RopeLocalConfig)
    class RopeLocalTIAT(nn.Module):
        def __init__(self, cfg: RopeLocalConfig, *, dim: int): ...

and built from a recipe node (a mapping with a ``name`` key plus that dataclass's fields)::

    block = build("temporal", recipe.model.temporal, path="model.temporal", dim=512)

``build`` validates the node against the dataclass (unknown keys name their full path and the
closest valid key), then calls ``plugin(cfg, **wiring)``: each part gets its own small config
plus the wiring its parent decides (widths, shared modules), never the whole recipe.

Plugins are found through the entry-point group ``tho.plugins`` (each entry point names a module
whose import registers plugins; the built-ins in ``plugins/`` use the same group), and through
modules a recipe lists under ``imports``. Entry points are loaded lazily, on the first lookup,
and a plugin that fails to import is recorded (``tho plugins doctor``), never fatal.
"""

from __future__ import annotations

import dataclasses
import difflib
import fnmatch
import importlib
import inspect
import os
import sys
import traceback
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any, Callable, Mapping

KINDS = ("backbone", "human_prior", "spatial", "temporal", "datamodule", "body_model", "object")
ENTRY_POINT_GROUP = "tho.plugins"
# Extra plugin modules for development, imported like entry points: THO_PLUGINS="pkg.mod,other".
ENV_PLUGINS = "THO_PLUGINS"


class RegistryError(KeyError):
    """A lookup or registration problem; the message says what to do."""

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0]) if self.args else ""


class ConfigError(ValueError):
    """A recipe node does not fit its plugin's config dataclass."""


@dataclass(frozen=True)
class Entry:
    kind: str
    name: str
    obj: Callable[..., Any]
    config: type | None
    origin: str  # where it was defined: "module:qualname (file:line)"
    source: str  # which entry point / module registered it ("builtin", "recipe import", ...)

    @property
    def doc(self) -> str:
        text = inspect.getdoc(self.obj) or ""
        return text.strip().splitlines()[0] if text.strip() else ""


@dataclass
class LoadFailure:
    source: str  # entry point "name = value" or module name
    error: str  # one line
    traceback: str


def _origin(obj: Any) -> str:
    mod = getattr(obj, "__module__", "?")
    qual = getattr(obj, "__qualname__", repr(obj))
    try:
        file = inspect.getsourcefile(obj) or "?"
        line = inspect.getsourcelines(obj)[1]
        where = f"{file}:{line}"
    except (TypeError, OSError):
        where = "?"
    return f"{mod}:{qual} ({where})"


def _same_object(a: Any, b: Any) -> bool:
    """Re-registering the same definition is a no-op (re-imports, notebook re-runs)."""
    if a is b:
        return True
    return (
        getattr(a, "__module__", None) == getattr(b, "__module__", None)
        and getattr(a, "__qualname__", None) == getattr(b, "__qualname__", None)
        and getattr(a, "__module__", None) is not None
    )


class Registry:
    """Name -> :class:`Entry` for one kind."""

    def __init__(self, kind: str):
        self.kind = kind
        self._entries: dict[str, Entry] = {}

    def add(self, name: str, obj: Callable[..., Any], config: type | None, source: str) -> None:
        if config is not None and not dataclasses.is_dataclass(config):
            raise RegistryError(
                f"{self.kind} plugin {name!r}: config must be a dataclass, got {config!r}"
            )
        old = self._entries.get(name)
        if old is not None:
            if _same_object(old.obj, obj):
                self._entries[name] = dataclasses.replace(old, obj=obj, config=config)
                return
            raise RegistryError(
                f"{self.kind} plugin name {name!r} is taken: already registered by "
                f"{old.origin} (from {old.source}); cannot also register {_origin(obj)}. "
                "Rename one of them."
            )
        self._entries[name] = Entry(self.kind, name, obj, config, _origin(obj), source)

    def names(self) -> list[str]:
        return sorted(self._entries)

    def __contains__(self, name: str) -> bool:
        return name in self._entries

    def get(self, name: str) -> Entry:
        if name not in self._entries:
            avail = self.names()
            close = difflib.get_close_matches(str(name), avail, n=1, cutoff=0.4)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            extra = ""
            if _state.failures:
                extra = " Some plugins failed to load; run `tho plugins doctor`."
            raise RegistryError(
                f"unknown {self.kind} {name!r}. Available: {', '.join(avail) or '(none)'}.{hint}{extra}"
            )
        return self._entries[name]


@dataclass
class _State:
    registries: dict[str, Registry] = field(default_factory=lambda: {k: Registry(k) for k in KINDS})
    entry_points_loaded: bool = False
    loading: bool = False
    current_source: str = "direct import"
    failures: list[LoadFailure] = field(default_factory=list)
    imported: set[str] = field(default_factory=set)


_state = _State()


def registry(kind: str) -> Registry:
    if kind not in _state.registries:
        close = difflib.get_close_matches(kind, KINDS, n=1)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        raise RegistryError(f"unknown plugin kind {kind!r}; kinds are {', '.join(KINDS)}.{hint}")
    return _state.registries[kind]


def register(kind: str, name: str, config: type | None = None) -> Callable[[Any], Any]:
    """Decorator: register ``obj`` as the ``kind`` plugin ``name`` with config dataclass ``config``."""
    reg = registry(kind)

    def deco(obj: Any) -> Any:
        reg.add(name, obj, config, _state.current_source)
        return obj

    return deco


# --------------------------------------------------------------------------- plugin discovery
def _import_source(module: str, source: str) -> bool:
    prev = _state.current_source
    _state.current_source = source
    try:
        importlib.import_module(module)
        _state.imported.add(module)
        # plugins of this module imported directly before (e.g. `import tho_plugins.temporal`)
        # were registered as "direct import": they come from this entry point all the same
        for reg in _state.registries.values():
            for name, e in list(reg._entries.items()):
                mod = getattr(e.obj, "__module__", "") or ""
                if e.source == "direct import" and (mod == module or mod.startswith(module + ".")):
                    reg._entries[name] = dataclasses.replace(e, source=source)
        return True
    except Exception as exc:  # noqa: BLE001 -- a broken plugin must never break the CLI
        _state.failures.append(
            LoadFailure(source, f"{type(exc).__name__}: {exc}".splitlines()[0], traceback.format_exc())
        )
        return False
    finally:
        _state.current_source = prev


def load_plugins() -> None:
    """Import every ``tho.plugins`` entry point (and ``$THO_PLUGINS``) once; record failures."""
    if _state.entry_points_loaded or _state.loading:
        return
    _state.loading = True
    try:
        eps = metadata.entry_points(group=ENTRY_POINT_GROUP)
        # builtin first so that third-party name clashes are reported against the built-in
        for ep in sorted(eps, key=lambda e: (e.name != "builtin", e.name)):
            label = f"entry point {ep.name} = {ep.value} ({getattr(ep.dist, 'name', '?')})"
            _import_source(ep.value.split(":")[0], label)
        for mod in filter(None, (m.strip() for m in os.environ.get(ENV_PLUGINS, "").split(","))):
            _import_source(mod, f"${ENV_PLUGINS} {mod}")
    finally:
        _state.loading = False
        _state.entry_points_loaded = True


def import_modules(modules: list[str] | tuple[str, ...], *, base_dir: str | None = None) -> None:
    """Import plugin modules a recipe lists (``imports:``); these failures are errors.

    Each item is a dotted module name or a path to a ``.py`` file (relative to ``base_dir``).
    """
    for mod in modules:
        if mod in _state.imported:
            continue
        if mod.endswith(".py"):
            path = mod if os.path.isabs(mod) or base_dir is None else os.path.join(base_dir, mod)
            if not os.path.isfile(path):
                raise RegistryError(f"recipe imports {mod!r}, but {path} does not exist")
            name = "tho_local_" + os.path.splitext(os.path.basename(path))[0]
            spec = importlib.util.spec_from_file_location(name, path)
            assert spec and spec.loader
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module
            prev = _state.current_source
            _state.current_source = f"recipe import {path}"
            try:
                spec.loader.exec_module(module)
            finally:
                _state.current_source = prev
        else:
            if base_dir and base_dir not in sys.path:
                sys.path.insert(0, base_dir)
            prev = _state.current_source
            _state.current_source = f"recipe import {mod}"
            try:
                importlib.import_module(mod)
            except ImportError as exc:
                raise RegistryError(f"recipe imports module {mod!r}, which failed to import: {exc}") from exc
            finally:
                _state.current_source = prev
        _state.imported.add(mod)


def failures() -> list[LoadFailure]:
    load_plugins()
    return list(_state.failures)


def get(kind: str, name: str) -> Entry:
    load_plugins()
    return registry(kind).get(name)


def list_plugins(kind: str = "*", pattern: str = "*") -> list[Entry]:
    """Entries whose kind and name match the shell-style wildcards ``kind`` and ``pattern``."""
    load_plugins()
    out = []
    for k in KINDS:
        if fnmatch.fnmatchcase(k, kind):
            reg = registry(k)
            out += [reg.get(n) for n in reg.names() if fnmatch.fnmatchcase(n, pattern)]
    return out


# --------------------------------------------------------------------------- building
def _suggest(key: str, valid: list[str]) -> str:
    close = difflib.get_close_matches(key, valid, n=1, cutoff=0.5)
    return f" Did you mean {close[0]!r}?" if close else ""


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def to_plain(node: Any) -> Any:
    """A recipe node (OmegaConf container) as plain Python containers, resolved; others unchanged."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf

        if isinstance(node, (DictConfig, ListConfig)):
            return OmegaConf.to_container(node, resolve=True)
    except ImportError:  # pragma: no cover
        pass
    return node


def make_config(config_cls: type, values: Mapping[str, Any], path: str) -> Any:
    """Instantiate dataclass ``config_cls`` from ``values``, strictly; nested dataclasses allowed."""
    fields = {f.name: f for f in dataclasses.fields(config_cls) if f.init}
    unknown = [k for k in values if k not in fields]
    if unknown:
        k = unknown[0]
        raise ConfigError(
            f"unknown config key {_join(path, k)!r}.{_suggest(k, list(fields))} "
            f"Valid keys under {path or 'the root'}: {', '.join(sorted(fields))}."
        )
    kwargs = {}
    hints = _type_hints(config_cls)
    for name, f in fields.items():
        if name not in values:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"missing required config key {_join(path, name)!r}")
            continue
        kwargs[name] = _coerce(values[name], hints.get(name, Any), _join(path, name))
    try:
        return config_cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as e:  # a dataclass's own __post_init__ checks: say where
        raise ConfigError(f"{path or 'recipe'}: {e}") from e


def _type_hints(cls: type) -> dict[str, Any]:
    import typing

    try:
        return typing.get_type_hints(cls)
    except Exception:  # noqa: BLE001 -- unresolvable forward refs: skip checking
        return {}


def _coerce(value: Any, hint: Any, path: str) -> Any:
    """Check ``value`` against the annotation ``hint``; int -> float is the only conversion."""
    import typing

    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if hint is Any or hint is object:
        return value
    if origin is typing.Union or (origin is not None and str(origin) == "<class 'types.UnionType'>"):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, path)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{path}: bad value {value!r}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{path!r} must be one of {list(args)}, got {value!r}{_suggest(str(value), [str(a) for a in args])}")
        return value
    if dataclasses.is_dataclass(hint):
        if isinstance(value, hint):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{path!r} must be a mapping, got {value!r}")
        return make_config(hint, value, path)
    if origin in (list, tuple, typing.Sequence) or hint in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path!r} must be a list, got {value!r}")
        item = args[0] if args else Any
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(f"{path!r} must have {len(args)} items, got {len(value)}")
            return tuple(_coerce(v, a, f"{path}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        conv = [_coerce(v, item, f"{path}[{i}]") for i, v in enumerate(value)]
        return tuple(conv) if origin is tuple else conv
    if origin in (dict, typing.Mapping) or hint is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{path!r} must be a mapping, got {value!r}")
        return dict(value)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path!r} must be a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path!r} must be an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path!r} must be true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path!r} must be a string, got {value!r}")
        return value
    return value


def node_name(node: Any, kind: str, path: str) -> str:
    node = to_plain(node)
    if isinstance(node, str):
        return node
    if not isinstance(node, Mapping) or "name" not in node:
        raise ConfigError(f"{path or kind!r} must be a mapping with a 'name' key naming a {kind} plugin")
    return node["name"]


def validate(kind: str, node: Any, path: str = "") -> Any:
    """Return the typed config for ``node`` (a mapping with ``name``, or just a name string)."""
    node = to_plain(node)
    name = node_name(node, kind, path)
    entry = get(kind, name)
    values = {} if isinstance(node, str) else {k: v for k, v in node.items() if k != "name"}
    if entry.config is None:
        if values:
            k = next(iter(values))
            raise ConfigError(f"unknown config key {_join(path, k)!r}: {kind} {name!r} takes no options")
        return None
    return make_config(entry.config, values, path)


def build(kind: str, node: Any, *, path: str | None = None, **wiring: Any) -> Any:
    """Validate ``node`` against its plugin's config and construct ``plugin(cfg, **wiring)``."""
    if path is None:
        path = _full_key(node) or kind
    cfg = validate(kind, node, path)
    entry = get(kind, node_name(node, kind, path))
    return entry.obj(cfg, **wiring) if entry.config is not None else entry.obj(**wiring)


def _full_key(node: Any) -> str:
    try:
        from omegaconf import DictConfig

        if isinstance(node, DictConfig):
            key = node._get_full_key(None)
            return str(key) if key else ""
    except Exception:  # noqa: BLE001
        pass
    return ""
