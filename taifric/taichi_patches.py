"""Small patches on Taichi 1.7's Python front end, for start-up (ARCHITECTURE.md, "Start-up").

Taichi re-runs its Python front end (source reading, AST transform of the kernel and of every
inlined ``ti.func``) on every kernel it loads, also on an offline-cache hit (the cache key is a
hash of the IR the front end builds, and Taichi 1.7 lets no other key be set from Python), and
inspects the caller's source line at every ``@ti.func``/``@ti.kernel`` decoration. Five
patches make the same work cheaper and change nothing Taichi computes (the same text is
parsed, the same IR comes out, with the same offline-cache keys; tests/test_runtime.py checks
each, and the keys of taifric's kernels against a process without the patches):

- ``remember_decorator_lines``: ``kernel_impl._inside_class`` (is a decorator inside a class
  body?) asked ``inspect.getframeinfo`` for one source line, and that scans ``sys.modules``
  (``inspect.getmodule``) at every decoration; read the line from linecache instead, the
  same line ``getframeinfo`` returns;
- ``remember_sources``: ``kernel_impl._get_tree_and_ctx`` reads, tokenizes and re-wraps a
  function's source at every call site it inlines (``getsourcefile``, ``getsourcelines``,
  ``textwrap.fill`` of every line, ``textwrap.dedent``); remember each per process (pure
  functions of their arguments). A source file edited while the process runs is not re-read;
  the bytecode that runs is the old one anyway;
- ``reuse_parsed_trees``: parse a ``ti.func``'s source once, not at each of its call sites
  (464 parses of 54 functions for the default kernel): a tree is lent to one inlining at a
  time and reset to its parsed state before the next (``_ParsedTree``);
- ``quick_node_dispatch``: the transformer's step into each AST node (``Builder.__call__``,
  ~20 000 per load) finds its ``build_*`` method by node class, not by name, and pushes its
  source position without a guard object;
- ``no_cyclic_gc_in_front_end``: Python's cyclic garbage collector pauses while Taichi builds a
  kernel's IR (it ran ~40 times in the default kernel's front end, over every object of the
  process).

They are applied when taifric is imported (``apply``), before its modules define their
``ti.func``s; they speed up any Taichi code of the process alike. The last changes what
Taichi prints, so it is applied by ``taifric.init`` only:

- ``short_source_positions``: Taichi formats a source excerpt with a caret line (textwrap)
  for every AST node it builds, used only in error messages; keep file, line and function
  (``TAIFRIC_TAICHI_EXCERPTS=1`` keeps the excerpts, when debugging a kernel).

Each patch checks that the Taichi function it replaces exists (another Taichi version: left
as it is; the two that replace a function by an edited copy of Taichi's apply to Taichi 1.7
only) and marks what it installed, so applying twice is harmless; ``ORIGINALS`` keeps what
was replaced (the tests compare both). ``TAIFRIC_TAICHI_PATCHES=0`` applies none of them.
"""
from __future__ import annotations

import ast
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


#: source text of a ti.func -> its parsed trees not lent to an inlining now (reuse_parsed_trees)
PARSED_TREES = {}
_LENT_TREES = {}  # id(tree) -> the _ParsedTree lent to an inlining now

_SHARED_NODES = (ast.expr_context, ast.operator, ast.unaryop, ast.cmpop, ast.boolop)


class _ParsedTree:
    """One parse of a ``ti.func``'s source text, lent to one inlining at a time.

    ``nodes`` are the tree's nodes (``ast.walk``), ``fresh_keys`` the attribute names each had
    when parsed. Taichi's transformer adds attributes to the nodes of a ``ti.func``'s tree
    (``ptr``, ``caller``) and changes none of the parsed ones; ``reset`` deletes every
    attribute a node did not have when parsed, so the tree is again what ``ast.parse`` gave."""

    __slots__ = ("text", "tree", "nodes", "fresh_keys")

    def __init__(self, text):
        self.text = text
        self.tree = ast.parse(text)
        # not the operator and context nodes (Load, Add, ...): ast.parse shares one of each
        # between all the trees it makes, so nothing done to them is the tree's own
        self.nodes = [node for node in ast.walk(self.tree) if not isinstance(node, _SHARED_NODES)]
        self.fresh_keys = [frozenset(node.__dict__) for node in self.nodes]

    def reset(self):
        for node, keys in zip(self.nodes, self.fresh_keys):
            attributes = node.__dict__
            if len(attributes) != len(keys):
                attributes.pop("ptr", None)  # what the transformer adds, nearly always alone
                if len(attributes) != len(keys):
                    for name in [name for name in attributes if name not in keys]:
                        del attributes[name]


def reuse_parsed_trees():
    """Parse each ``ti.func``'s source once per process, not at every call site it is inlined
    at: ``_get_tree_and_ctx`` (Taichi 1.7's, line for line, but for where the tree comes from)
    lends a parsed tree, reset to its parsed state, and ``transform_tree`` gives it back when
    the inlining is done. A ``ti.func`` inlined inside its own inlining (nested) gets a tree of
    its own. Kernels and real functions (``ti.real_func``) are parsed as before (their
    transform reassigns parsed fields)."""
    kernel_impl = _kernel_impl()
    if kernel_impl is None or not _taichi_is_1_7():
        return
    old = getattr(kernel_impl, "_get_tree_and_ctx", None)
    old_transform = getattr(kernel_impl, "transform_tree", None)
    if old is None or old_transform is None or getattr(old, "_taifric", False):
        return
    free, lent = PARSED_TREES, _LENT_TREES

    def _get_tree_and_ctx(self, excluded_parameters=(), is_kernel=True, arg_features=None, args=None,
                          ast_builder=None, is_real_function=False):
        file = kernel_impl.getsourcefile(self.func)
        src, start_lineno = kernel_impl.getsourcelines(self.func)
        src = [kernel_impl.textwrap.fill(line, tabsize=4, width=9999) for line in src]
        text = kernel_impl.textwrap.dedent("\n".join(src))
        if is_kernel or is_real_function:
            tree = ast.parse(text)
        else:
            spare = free.get(text)
            parsed = spare.pop() if spare else None
            if parsed is None:
                parsed = _ParsedTree(text)
            else:
                parsed.reset()
            tree = parsed.tree
            lent[id(tree)] = parsed

        func_body = tree.body[0]
        func_body.decorator_list = []

        global_vars = kernel_impl._get_global_vars(self.func)

        if is_kernel or is_real_function:
            # inject template parameters into globals
            for i in self.template_slot_locations:
                template_var_name = self.arguments[i].name
                global_vars[template_var_name] = args[i]

        return tree, kernel_impl.ASTTransformerContext(
            excluded_parameters=excluded_parameters,
            is_kernel=is_kernel,
            func=self,
            arg_features=arg_features,
            global_vars=global_vars,
            argument_data=args,
            src=src,
            start_lineno=start_lineno,
            file=file,
            ast_builder=ast_builder,
            is_real_function=is_real_function,
        )

    def transform_tree(tree, ctx):
        try:
            return old_transform(tree, ctx)
        finally:
            parsed = lent.pop(id(tree), None)
            if parsed is not None:
                free.setdefault(parsed.text, []).append(parsed)

    _get_tree_and_ctx._taifric = True
    transform_tree._taifric = True
    ORIGINALS[(kernel_impl, "_get_tree_and_ctx")] = old
    ORIGINALS[(kernel_impl, "transform_tree")] = old_transform
    kernel_impl._get_tree_and_ctx = _get_tree_and_ctx
    kernel_impl.transform_tree = transform_tree


def quick_node_dispatch():
    """``Builder.__call__`` (the transformer's step into every AST node) with its per-node
    overhead cut: the ``build_<NodeClass>`` method and whether the node has a source position
    are looked up once per node class instead of by name at every node, and the source-position
    stack is pushed and popped in place of a ``SrcInfoGuard`` object (the same list, the same
    entries). The error handling is Taichi 1.7's, line for line."""
    if not _taichi_is_1_7():
        return
    try:
        from taichi.lang import impl
        from taichi.lang.ast import ast_transformer_utils as utils
        from taichi.lang.exception import TaichiCompilationError, TaichiSyntaxError, handle_exception_from_cpp
    except ImportError:
        return
    old = getattr(utils.Builder, "__call__", None)
    if old is None or getattr(old, "_taifric", False):
        return
    import traceback
    methods = {}  # (builder class, node class) -> (build method or None, has a source position)

    def __call__(self, ctx, node):
        kind = (self.__class__, node.__class__)
        found = methods.get(kind)
        if found is None:
            found = methods[kind] = (getattr(self, "build_" + node.__class__.__name__, None),
                                     isinstance(node, (ast.stmt, ast.expr)))
        method, positioned = found
        try:
            if method is None:
                error_msg = f'Unsupported node "{node.__class__.__name__}"'
                raise TaichiSyntaxError(error_msg)
            info = ctx.get_pos_info(node) if positioned else ""
            stack = impl.get_runtime().src_info_stack
            stack.append(info)
            try:
                return method(ctx, node)
            finally:
                stack.pop()
        except Exception as e:
            if impl.get_runtime().print_full_traceback:
                raise e
            if ctx.raised or not isinstance(node, (ast.stmt, ast.expr)):
                raise e.with_traceback(None)
            ctx.raised = True
            e = handle_exception_from_cpp(e)
            if not isinstance(e, TaichiCompilationError):
                msg = ctx.get_pos_info(node) + traceback.format_exc()
                raise TaichiCompilationError(msg) from None
            msg = ctx.get_pos_info(node) + str(e)
            raise type(e)(msg) from None

    __call__._taifric = True
    ORIGINALS[(utils.Builder, "__call__")] = old
    utils.Builder.__call__ = __call__


def no_cyclic_gc_in_front_end():
    """No cyclic garbage collection while Taichi builds a kernel's IR (``Kernel.materialize``:
    the front end; the compile and the load come later, at the launch). The front end makes
    tens of thousands of short-lived objects, so Python's collector ran about 45 times in the
    default kernel's, once over every object of the process (numpy's, Taichi's). It frees only what
    nothing reaches, so it changes nothing the front end computes; the garbage of the front end
    waits for the next collection after it (measured: +1 MB peak for the default kernel). A
    process that had turned the collector off keeps it off."""
    kernel_impl = _kernel_impl()
    kernel = getattr(kernel_impl, "Kernel", None)
    old = getattr(kernel, "materialize", None)
    if old is None or getattr(old, "_taifric", False):
        return
    import gc

    def materialize(self, *args, **kwargs):
        was_on = gc.isenabled()
        gc.disable()
        try:
            return old(self, *args, **kwargs)
        finally:
            if was_on:
                gc.enable()

    materialize._taifric = True
    ORIGINALS[(kernel, "materialize")] = old
    kernel.materialize = materialize


def _taichi_is_1_7():
    """The patches that replace a Taichi function by a copy of it are for Taichi 1.7 only."""
    try:
        import taichi
        return tuple(taichi.__version__[:2]) == (1, 7)
    except (ImportError, AttributeError, TypeError):
        return False


def short_source_positions():
    """File, line and function instead of Taichi's source excerpt per AST node."""
    if os.environ.get("TAIFRIC_TAICHI_EXCERPTS", "0") == "1" or not enabled():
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


def enabled() -> bool:
    """``TAIFRIC_TAICHI_PATCHES=0`` leaves Taichi as it is (to compare against, or to rule the
    patches out when something goes wrong); default 1. At import any other value counts as 1;
    ``taifric.init`` refuses it (``check_setting``)."""
    return os.environ.get("TAIFRIC_TAICHI_PATCHES", "1") != "0"


def check_setting():
    """A one-line ParameterError for a TAIFRIC_TAICHI_PATCHES other than 0 or 1."""
    value = os.environ.get("TAIFRIC_TAICHI_PATCHES", "1")
    if value not in ("0", "1"):
        from .errors import ParameterError
        raise ParameterError("TAIFRIC_TAICHI_PATCHES", f"got {value!r}", "1 (default) or 0")


def apply():
    """The patches that change no result or message: at taifric's import."""
    if not enabled():
        return
    remember_decorator_lines()
    remember_sources()
    reuse_parsed_trees()
    quick_node_dispatch()
    no_cyclic_gc_in_front_end()
