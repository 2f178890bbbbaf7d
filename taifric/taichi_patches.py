"""Three small patches on Taichi 1.7's Python front end, for start-up (ARCHITECTURE.md, "Start-up").

Taichi re-runs its Python front end (source reading, AST transform of the kernel and of every
inlined ``ti.func``) on every kernel it loads, also on an offline-cache hit, and inspects the
caller's source line at every ``@ti.func``/``@ti.kernel`` decoration. Two patches make the
same work cheaper and change nothing Taichi computes (the same text is parsed, the same
kernels come out, with the same offline-cache keys; tests/test_runtime.py checks each):

- ``remember_decorator_lines``: ``kernel_impl._inside_class`` (is a decorator inside a class
  body?) asked ``inspect.getframeinfo`` for one source line, and that scans ``sys.modules``
  (``inspect.getmodule``) at every decoration; read the line from linecache instead, the
  same line ``getframeinfo`` returns;
- ``remember_sources``: ``kernel_impl._get_tree_and_ctx`` reads, tokenizes and re-wraps a
  function's source at every call site it inlines (``getsourcefile``, ``getsourcelines``,
  ``textwrap.fill`` of every line, ``textwrap.dedent``); remember each per process (pure
  functions of their arguments). A source file edited while the process runs is not re-read;
  the bytecode that runs is the old one anyway.

They are applied when taifric is imported (``apply``), before its modules define their
``ti.func``s; they speed up any Taichi code of the process alike. The third changes what
Taichi prints, so it is applied by ``taifric.init`` only:

- ``short_source_positions``: Taichi formats a source excerpt with a caret line (textwrap)
  for every AST node it builds, used only in error messages; keep file, line and function
  (``TAIFRIC_TAICHI_EXCERPTS=1`` keeps the excerpts, when debugging a kernel).

Each patch checks that the Taichi function it replaces exists (another Taichi version: left
as it is) and marks what it installed, so applying twice is harmless; ``ORIGINALS`` keeps
what was replaced (the tests compare both).
"""
from __future__ import annotations

import functools
import linecache
import os
import sys

#: (module, attribute name) -> Taichi's own object that a patch replaced
ORIGINALS = {}


def _kernel_impl():
    try:
        from taichi.lang import kernel_impl
    except ImportError:  # not Taichi 1.x's layout: leave it as it is
        return None
    return kernel_impl


def remember_decorator_lines():
    """``_inside_class`` with the source line read from linecache (see the module docstring)."""
    kernel_impl = _kernel_impl()
    old = getattr(kernel_impl, "_inside_class", None)
    patterns = getattr(kernel_impl, "_KERNEL_CLASS_STACKFRAME_STMT_RES", None)
    if old is None or patterns is None or getattr(old, "_taifric", False):
        return

    def _inside_class(level_of_class_stackframe):
        # the same frame as Taichi's (called from the same place), the same line as
        # inspect.getframeinfo(frame, context=1).code_context[0] (clamped to the file's end)
        try:
            frame = sys._getframe(level_of_class_stackframe)
            lines = linecache.getlines(frame.f_code.co_filename, frame.f_globals)
            if not lines:
                return False
            first_statement = lines[max(0, min(frame.f_lineno - 1, len(lines) - 1))].strip()
            return any(p.match(first_statement) for p in patterns)
        except Exception:  # Taichi's: any failure means "not in a class"
            return False

    _inside_class._taifric = True
    ORIGINALS[(kernel_impl, "_inside_class")] = old
    kernel_impl._inside_class = _inside_class


class _RememberingTextwrap:
    """The textwrap module, with ``fill`` and ``dedent`` remembering their results."""

    def __init__(self, module):
        self._module = module
        self.fill = functools.lru_cache(maxsize=None)(module.fill)
        self.dedent = functools.lru_cache(maxsize=None)(module.dedent)

    def __getattr__(self, name):
        return getattr(self._module, name)


def remember_sources():
    """Read each function's source file name and lines once per process; remember fill and
    dedent (see the module docstring)."""
    kernel_impl = _kernel_impl()
    read = getattr(kernel_impl, "getsourcelines", None)
    if read is None or getattr(read, "_taifric", False):
        return
    seen = {}

    def getsourcelines(func):
        if func not in seen:
            seen[func] = read(func)
        lines, start = seen[func]
        return list(lines), start

    getsourcelines._taifric = True
    ORIGINALS[(kernel_impl, "getsourcelines")] = read
    kernel_impl.getsourcelines = getsourcelines
    find = getattr(kernel_impl, "getsourcefile", None)
    if find is not None:
        ORIGINALS[(kernel_impl, "getsourcefile")] = find
        kernel_impl.getsourcefile = functools.lru_cache(maxsize=None)(find)
    wrap = getattr(kernel_impl, "textwrap", None)
    if wrap is not None and hasattr(wrap, "fill") and hasattr(wrap, "dedent"):
        ORIGINALS[(kernel_impl, "textwrap")] = wrap
        kernel_impl.textwrap = _RememberingTextwrap(wrap)


def short_source_positions():
    """File, line and function instead of Taichi's source excerpt per AST node."""
    if os.environ.get("TAIFRIC_TAICHI_EXCERPTS", "0") == "1":
        return
    try:
        from taichi.lang.ast.ast_transformer_utils import ASTTransformerContext
    except ImportError:  # another Taichi: leave it as it is
        return
    if not hasattr(ASTTransformerContext, "get_pos_info") or getattr(ASTTransformerContext.get_pos_info,
                                                                     "_taifric", False):
        return

    def get_pos_info(self, node):
        return f'File "{self.file}", line {node.lineno + self.lineno_offset}, in {self.func.func.__name__}:\n'

    get_pos_info._taifric = True
    ORIGINALS[(ASTTransformerContext, "get_pos_info")] = ASTTransformerContext.get_pos_info
    ASTTransformerContext.get_pos_info = get_pos_info


def apply():
    """The patches that change no result or message: at taifric's import."""
    remember_decorator_lines()
    remember_sources()
