"""
The one way an experiment file or a bag's stored experiment is read: bounded YAML.

The rule (issue 11): input we did not write is read with bounded work and memory, and every way it can be
wrong is one line naming the source.
- only a regular file is read (a FIFO, a device or a directory would block or never end), at most
  MAX_BYTES of it (an experiment file is a few hundred bytes);
- the text is UTF-8; a byte that is not says where it is;
- aliases (``*name``) are refused: an alias bomb expands exponentially, and experiment files need none;
- nesting deeper than MAX_DEPTH is refused;
- a key given twice in one mapping is refused (YAML says keys are unique; PyYAML silently keeps the last);
- numbers are read as YAML 1.2 reads them: ``1.0e12`` and ``1e12`` are floats (YAML 1.1, PyYAML's default,
  reads them as strings); an integer literal longer than MAX_INTEGER_DIGITS is refused.
"""
from __future__ import annotations

import os
import re
import stat

import yaml

MAX_BYTES = 1 << 20
MAX_DEPTH = 32
MAX_INTEGER_DIGITS = 400


class BoundedYAMLError(ValueError):
    """Input that the bounded reader refuses; the message names the source and what is wrong, on one line."""


def _where(mark) -> str:
    return f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""


class _BoundedLoader(yaml.SafeLoader):
    """yaml.SafeLoader without aliases, with a depth limit, unique keys, YAML 1.2 floats."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(None, None, f"alias *{event.anchor} refused (aliases are not "
                                                          f"allowed in experiment files)", event.start_mark)
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise yaml.composer.ComposerError(None, None, f"nested deeper than {MAX_DEPTH} levels",
                                                  self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                try:
                    duplicate = key in seen
                    seen.add(key)
                except TypeError:
                    raise yaml.constructor.ConstructorError(None, None, f"unhashable key {key!r}",
                                                            key_node.start_mark) from None
                if duplicate:
                    raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}",
                                                            key_node.start_mark)
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node):
        digits = sum(c.isdigit() for c in str(node.value))
        if digits > MAX_INTEGER_DIGITS:
            raise yaml.constructor.ConstructorError(None, None, f"integer of {digits} digits (at most "
                                                                f"{MAX_INTEGER_DIGITS})", node.start_mark)
        return super().construct_yaml_int(node)


_BoundedLoader.add_constructor("tag:yaml.org,2002:int", _BoundedLoader.construct_yaml_int)
_BoundedLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)$"),
    list("-+.0123456789"))


def loads(text: str, source: str, max_bytes: int = MAX_BYTES):
    """Parse YAML text under the rules above; BoundedYAMLError('<source>: ...') otherwise."""
    if len(text) > max_bytes:
        raise BoundedYAMLError(f"{source}: {len(text)} characters, more than the {max_bytes} allowed; refused")
    try:
        return yaml.load(text, Loader=_BoundedLoader)
    except yaml.MarkedYAMLError as error:
        problem = error.problem or error.context or "invalid"
        raise BoundedYAMLError(f"{source}: not valid YAML: {problem}{_where(error.problem_mark)}") from None
    except yaml.YAMLError as error:
        raise BoundedYAMLError(f"{source}: not valid YAML: {' '.join(str(error).split())}") from None
    except RecursionError:
        raise BoundedYAMLError(f"{source}: not valid YAML: nested too deeply") from None


def read_text(path, what: str = "experiment file", max_bytes: int = MAX_BYTES) -> str:
    """
    Return the UTF-8 text of a regular file of at most MAX_BYTES; BoundedYAMLError naming the file otherwise.

    The file is opened non-blocking and checked after opening (fstat), so a FIFO put in its place between
    the check and the read cannot block the reader.
    """
    path = os.fspath(path)
    try:
        descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise BoundedYAMLError(f"{path}: {what} not found") from None
    except OSError as error:
        raise BoundedYAMLError(f"{path}: cannot open the {what}: {error.strerror}") from None
    mode = os.fstat(descriptor).st_mode         # before fdopen, which refuses a directory with a traceback
    if not stat.S_ISREG(mode):
        os.close(descriptor)
        kind = "a directory" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else \
            "a socket" if stat.S_ISSOCK(mode) else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) \
            else "not a regular file"
        raise BoundedYAMLError(f"{path}: the {what} is {kind}, not a regular file")
    with os.fdopen(descriptor, "rb") as handle:
        try:
            data = handle.read(max_bytes + 1)
        except OSError as error:
            raise BoundedYAMLError(f"{path}: cannot read the {what}: {error.strerror}") from None
    if len(data) > max_bytes:
        raise BoundedYAMLError(f"{path}: the {what} is larger than {max_bytes} bytes; refused")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        line = data[:error.start].count(b"\n") + 1
        raise BoundedYAMLError(f"{path}: not UTF-8 text: byte 0x{data[error.start]:02x} at offset {error.start} "
                               f"(line {line})") from None


def load_file(path, what: str = "experiment file"):
    """read_text then loads: the parsed YAML of a file, bounded."""
    return loads(read_text(path, what), os.fspath(path))
