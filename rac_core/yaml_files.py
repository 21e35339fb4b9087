"""Reading YAML settings files within safe limits: size, values (aliases expanded), nesting depth."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

__all__ = ["read_yaml", "read_yaml_mapping", "YAMLFileError", "YAML_MAX_BYTES", "YAML_MAX_VALUES", "YAML_MAX_DEPTH"]


YAML_MAX_BYTES = 4 * 1024 * 1024
"""Largest YAML file read: configs are a few kilobytes, so anything larger is a mistake (or an attack)."""
YAML_MAX_VALUES = 50_000
"""Most values (scalars, lists and mappings) a YAML file may hold, counting the content of an alias
at every use: a few hundred lines of aliases can otherwise expand to billions of values."""
YAML_MAX_DEPTH = 64
"""Deepest nesting of lists and mappings in a YAML file, the top-level mapping counting as one
(configs nest a few levels)."""
_PROBLEM_CHARS = 200  # PyYAML problems may quote anchors or tags of any length


class YAMLFileError(ValueError):
    """A YAML file cannot be read: not a regular file, too large, not UTF-8, not valid YAML, over
    :data:`YAML_MAX_VALUES` or :data:`YAML_MAX_DEPTH`, or (for a mapping) of the wrong shape.

    Attributes:
        path: the file.
        problem: what is wrong, without the file (the message is ``"<path>: <problem>"``).
    """

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{path}: {problem}")


def read_yaml(path: str | Path, what: str = "YAML file") -> Any:
    """The content of a YAML file (``None`` when it is empty), read within safe limits.

    Only plain data is built (PyYAML's safe schema). Before anything is built the file is refused
    when it exceeds :data:`YAML_MAX_BYTES`, :data:`YAML_MAX_VALUES` (aliases expanded) or
    :data:`YAML_MAX_DEPTH`, so a hostile file fails in milliseconds instead of exhausting memory.

    Args:
        path: the file.
        what: what the file is, for messages, e.g. ``"study config"``.

    Raises:
        FileNotFoundError: no such file (``"<what> not found: <path>"``).
        YAMLFileError: any other reason the file cannot be read, with the file, and for syntax
            errors the line and column.
    """
    path = Path(path)
    return _parse_yaml(_read_config_text(path, what), path)


def read_yaml_mapping(path: str | Path, what: str, allow_empty: bool = True) -> dict:
    """The top-level mapping of a YAML file read by :func:`read_yaml` (an empty file: ``{}``).

    Args:
        path: the file.
        what: what the file is, for messages, e.g. ``"experiment config"``.
        allow_empty: whether an empty file (or one holding only comments) means ``{}``; when False it
            is refused, so that an empty file is not mistaken for a request for every default.

    Raises:
        FileNotFoundError: no such file (named with ``what``).
        YAMLFileError: as :func:`read_yaml`, and when the file holds something other than a mapping.
    """
    data = read_yaml(path, what)
    if data is None:
        if not allow_empty:
            raise YAMLFileError(path, f"the {what} is empty; write the fields you want, or {{}} for the defaults")
        return {}
    if not isinstance(data, dict):
        raise YAMLFileError(path, f"expected a mapping of fields at the top level of the {what}, got {type(data).__name__}")
    return data


def _read_config_text(path: Path, what: str) -> str:
    """The UTF-8 text of a regular file of at most :data:`YAML_MAX_BYTES` bytes."""
    from rac_core.io import TextFileError, read_small_text

    try:
        return read_small_text(path, YAML_MAX_BYTES)
    except FileNotFoundError:
        raise FileNotFoundError(f"{what} not found: {path}") from None
    except TextFileError as exc:
        raise YAMLFileError(path, f"the {what} {exc.problem}") from None


def _parse_yaml(text: str, path: Path) -> Any:
    """Parse ``text`` (the content of ``path``) with the bounded safe loader."""
    import yaml

    loader = _bounded_loader(yaml.__with_libyaml__)(text)
    try:
        return loader.get_single_data()
    except _YAMLLimitError as exc:
        raise YAMLFileError(path, str(exc)) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        context = f" ({exc.context})" if exc.context and exc.problem else ""
        raise YAMLFileError(path, f"not valid YAML{where}: {_shorten((exc.problem or str(exc)) + context)}") from None
    except yaml.YAMLError as exc:  # e.g. a control character (a ReaderError has a position, no mark)
        raise YAMLFileError(path, f"not valid YAML: {_shorten(str(exc))}") from None
    except ValueError as exc:  # a value PyYAML recognises but cannot build, e.g. the date 2024-13-01
        raise YAMLFileError(path, f"not valid YAML: {_shorten(str(exc))}") from None
    finally:
        loader.dispose()


def _shorten(problem: str) -> str:
    return problem if len(problem) <= _PROBLEM_CHARS else problem[:_PROBLEM_CHARS] + "..."


class _YAMLLimitError(Exception):
    """A YAML file exceeds :data:`YAML_MAX_VALUES` or :data:`YAML_MAX_DEPTH` (the message says where)."""


@functools.lru_cache(maxsize=None)
def _bounded_loader(libyaml: bool) -> type:
    """A safe loader class that counts what it composes: libyaml's parser when ``libyaml`` (fast, in
    C), PyYAML's own otherwise; composition, the counting and construction are PyYAML's in both."""
    import yaml
    from yaml.composer import Composer
    from yaml.events import AliasEvent

    class BoundedComposer(Composer):
        """PyYAML's composer, refusing a document beyond the value or depth limits.

        A value's size is the number of values composed while composing it; an alias adds its
        anchor's size, so the count is that of the document with every alias expanded, known
        before anything is constructed.
        """

        def __init__(self) -> None:
            super().__init__()
            self._values = 0
            self._depth = 0
            self._sizes: dict[int, int] = {}  # id(node) -> size, once the node is complete

        def compose_node(self, parent, index):  # noqa: ANN001, ANN202 - PyYAML's signature
            event = self.peek_event()
            if isinstance(event, AliasEvent):
                target = self.anchors.get(event.anchor)
                if target is not None:  # an undefined alias is PyYAML's error, below
                    if id(target) not in self._sizes:
                        raise _YAMLLimitError(f"alias *{_shorten(event.anchor)} {_where(event)} refers to a value that contains it")
                    self._count(self._sizes[id(target)], event)
                return super().compose_node(parent, index)
            self._depth += 1
            if self._depth > YAML_MAX_DEPTH:
                raise _YAMLLimitError(f"nested deeper than the limit of {YAML_MAX_DEPTH} levels {_where(event)}")
            before = self._values
            self._count(1, event)
            try:
                node = super().compose_node(parent, index)
            finally:
                self._depth -= 1
            self._sizes[id(node)] = self._values - before
            return node

        def _count(self, values: int, event) -> None:  # noqa: ANN001
            self._values += values
            if self._values > YAML_MAX_VALUES:
                raise _YAMLLimitError(
                    f"more than the limit of {YAML_MAX_VALUES:,} values {_where(event)}, counting the content of "
                    "every alias at each use"
                )

    if libyaml:
        from yaml.cyaml import CParser

        class Loader(BoundedComposer, CParser, yaml.constructor.SafeConstructor, yaml.resolver.Resolver):
            def __init__(self, stream: str) -> None:
                CParser.__init__(self, stream)
                BoundedComposer.__init__(self)
                yaml.constructor.SafeConstructor.__init__(self)
                yaml.resolver.Resolver.__init__(self)
    else:
        from yaml.parser import Parser
        from yaml.reader import Reader
        from yaml.scanner import Scanner

        class Loader(BoundedComposer, Reader, Scanner, Parser, yaml.constructor.SafeConstructor, yaml.resolver.Resolver):  # type: ignore[no-redef]
            def __init__(self, stream: str) -> None:
                Reader.__init__(self, stream)
                Scanner.__init__(self)
                Parser.__init__(self)
                BoundedComposer.__init__(self)
                yaml.constructor.SafeConstructor.__init__(self)
                yaml.resolver.Resolver.__init__(self)

    return Loader


def _where(event) -> str:  # noqa: ANN001
    mark = event.start_mark
    return f"at line {mark.line + 1}, column {mark.column + 1}"
