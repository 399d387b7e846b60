"""A small POSIX ``sh`` for the virtual ADB device: the command line a ``shell:`` stream
carries is parsed the way Android's ``/system/bin/sh`` (mksh) parses it.

It exists so that the escaping of typed text is tested against real shell semantics: an
unquoted ``;``, ``&&``, ``|``, newline, ``$(...)`` or backtick really does run a second
command here, and every simple command that runs is recorded.  Supported: single and
double quotes, backslashes, ``$NAME`` / ``${NAME}`` / ``$?`` expansion with field
splitting, ``$(...)`` and backtick substitution, ``~``, comments, ``NAME=value``
assignments, ``;`` ``&`` ``&&`` ``||`` ``|`` and newlines, redirections (``>``, ``>>``,
``<``, ``2>``, ``2>&1``).  Not supported, and a syntax error rather than a silent
misparse: subshells, ``{ }`` groups, ``if``/``for``/``while``/``case``, here-documents,
arithmetic.  Globs are left literal (what mksh does when nothing matches).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Callable

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_ASSIGN = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)=")
_RESERVED = {"if", "then", "else", "elif", "fi", "for", "while", "until", "do", "done", "case", "esac",
             "{", "}", "!", "function", "select", "[["}
_OPERATORS = (";;", "&&", "||", ">>", ">&", "<&", "<<", ";", "&", "|", "(", ")", "<", ">")


class ShellSyntaxError(ValueError):
    """A command line this shell cannot parse (the message is what sh would print)."""


@dataclass
class Word:
    """A word as lexed: (kind, value, quoted) pieces; kind is lit, var or cmd."""

    pieces: list[tuple[str, str, bool]] = field(default_factory=list)

    def literal(self) -> str | None:
        """The word's text if it has no expansions and no quotes (for keyword checks)."""
        if all(k == "lit" and not q for k, _, q in self.pieces):
            return "".join(v for _, v, _ in self.pieces)
        return None


@dataclass
class Redirect:
    fd: int
    op: str  # '>', '>>', '<', '>&'
    target: Word


@dataclass
class Simple:
    words: list[Word]
    redirects: list[Redirect]


# a pipeline is a list of Simple; a list is [(pipeline, connector)] with connector in ; & && ||
Pipeline = list[Simple]


def _lex_double(src: str, i: int, get_word: Callable[[], Word]) -> int:
    w = get_word()
    buf: list[str] = []
    n = len(src)
    w.pieces.append(("lit", "", True))  # "" is a word even when empty
    while True:
        if i >= n:
            raise ShellSyntaxError("no closing quote")
        c = src[i]
        if c == '"':
            if buf:
                w.pieces.append(("lit", "".join(buf), True))
            return i + 1
        if c == "\\" and i + 1 < n and src[i + 1] in '$`"\\\n':
            if src[i + 1] != "\n":
                buf.append(src[i + 1])
            i += 2
        elif c in "$`":
            if buf:
                w.pieces.append(("lit", "".join(buf), True))
                buf = []
            i = (_lex_dollar if c == "$" else _lex_backtick)(src, i, w, quoted=True)
        else:
            buf.append(c)
            i += 1


def _lex_dollar(src: str, i: int, w: Word, quoted: bool) -> int:
    n = len(src)
    j = i + 1
    if j < n and src[j] == "(":
        if j + 1 < n and src[j + 1] == "(":
            raise ShellSyntaxError("syntax error: arithmetic expansion is not supported")
        end = _matching_paren(src, j)
        w.pieces.append(("cmd", src[j + 1:end], quoted))
        return end + 1
    if j < n and src[j] == "{":
        end = src.find("}", j)
        if end < 0:
            raise ShellSyntaxError("syntax error: missing '}'")
        name = src[j + 1:end]
        if not (_NAME.fullmatch(name) or name in ("?", "$", "#", "!", "@", "*") or name.isdigit()):
            raise ShellSyntaxError(f"${{{name}}}: bad substitution")
        w.pieces.append(("var", name, quoted))
        return end + 1
    m = _NAME.match(src, j)
    if m:
        w.pieces.append(("var", m.group(0), quoted))
        return m.end()
    if j < n and (src[j] in "?$#!@*" or src[j].isdigit()):
        w.pieces.append(("var", src[j], quoted))
        return j + 1
    w.pieces.append(("lit", "$", quoted))
    return j


def _lex_backtick(src: str, i: int, w: Word, quoted: bool) -> int:
    j, buf = i + 1, []
    while True:
        if j >= len(src):
            raise ShellSyntaxError("no closing quote")
        c = src[j]
        if c == "`":
            w.pieces.append(("cmd", "".join(buf), quoted))
            return j + 1
        if c == "\\" and j + 1 < len(src) and src[j + 1] in "$`\\":
            buf.append(src[j + 1])
            j += 2
        else:
            buf.append(c)
            j += 1


def _matching_paren(src: str, j: int) -> int:
    depth, k = 0, j
    while k < len(src):
        c = src[k]
        if c == "\\":
            k += 2
            continue
        if c == "'":
            e = src.find("'", k + 1)
            if e < 0:
                break
            k = e + 1
            continue
        if c == "(":
            depth += 1
        elif c == ")":
            depth -= 1
            if depth == 0:
                return k
        k += 1
    raise ShellSyntaxError("syntax error: missing ')'")


def parse(src: str) -> list[tuple[Pipeline, str]]:
    """The command list of ``src``: [(pipeline, connector after it)]."""
    tokens = _lex(src)
    result: list[tuple[Pipeline, str]] = []
    pipeline: Pipeline = []
    words: list[Word] = []
    redirects: list[Redirect] = []
    io: int | None = None
    pipe_open = False
    k = 0

    def finish_simple() -> None:
        nonlocal words, redirects, pipe_open
        first = words[0].literal() if words else None
        if first in _RESERVED:
            raise ShellSyntaxError(f"syntax error: '{first}' is not supported here")
        pipeline.append(Simple(words, redirects))
        words, redirects, pipe_open = [], [], False

    while k < len(tokens):
        tok = tokens[k]
        if isinstance(tok, Word):
            words.append(tok)
        elif isinstance(tok, tuple):
            io = tok[1]
        elif tok in ("<", ">", ">>", ">&", "<&"):
            if k + 1 >= len(tokens) or not isinstance(tokens[k + 1], Word):
                raise ShellSyntaxError(f"syntax error: '{tok}' needs a file")
            fd = io if io is not None else (0 if tok.startswith("<") else 1)
            redirects.append(Redirect(fd, tok, tokens[k + 1]))
            io = None
            k += 1
        elif tok == "|":
            if not (words or redirects):
                raise ShellSyntaxError("syntax error: '|' unexpected")
            finish_simple()
            pipe_open = True
        elif tok == "\n":
            if words or redirects:
                finish_simple()
            if pipe_open:
                raise ShellSyntaxError("syntax error: newline after '|' is not supported")
            if pipeline:
                result.append((pipeline, ";"))
                pipeline = []
        else:  # ; & && ||
            if words or redirects:
                finish_simple()
            if not pipeline or pipe_open:
                raise ShellSyntaxError(f"syntax error: '{tok}' unexpected")
            result.append((pipeline, tok))
            pipeline = []
        k += 1
    if words or redirects:
        finish_simple()
    if pipe_open:
        raise ShellSyntaxError("syntax error: unexpected end of file")
    if pipeline:
        result.append((pipeline, ";"))
    elif result and result[-1][1] in ("&&", "||"):
        raise ShellSyntaxError("syntax error: unexpected end of file")
    return result


def _lex(src: str) -> list[object]:
    """Tokens: operator strings, ``Word`` objects, and ('io', n) markers before redirections."""
    state: dict[str, Word | None] = {"w": None}
    tokens: list[object] = []
    i, n = 0, len(src)

    def cur() -> Word:
        if state["w"] is None:
            state["w"] = Word()
        return state["w"]

    def end_word() -> None:
        w = state["w"]
        if w is not None:
            merged: list[tuple[str, str, bool]] = []
            for piece in w.pieces:  # adjacent literals of one kind become one piece
                if merged and piece[0] == "lit" == merged[-1][0] and piece[2] == merged[-1][2]:
                    merged[-1] = ("lit", merged[-1][1] + piece[1], piece[2])
                else:
                    merged.append(piece)
            w.pieces = merged
            tokens.append(w)
            state["w"] = None

    while i < n:
        c = src[i]
        w = state["w"]
        if c in " \t":
            end_word()
            i += 1
        elif c == "\n":
            end_word()
            tokens.append("\n")
            i += 1
        elif c == "#" and w is None:
            while i < n and src[i] != "\n":
                i += 1
        elif c in ";&|()<>":
            lw = w.literal() if w is not None else None
            if c in "<>" and lw is not None and lw.isdigit():
                state["w"] = None
                tokens.append(("io", int(lw)))
            else:
                end_word()
            op = next(o for o in _OPERATORS if src.startswith(o, i))
            if op in (";;", "<<", "(", ")"):
                raise ShellSyntaxError(f"syntax error: '{op}' unexpected")
            tokens.append(op)
            i += len(op)
        elif c == "\\":
            if i + 1 >= n:
                cur().pieces.append(("lit", "\\", False))
                i += 1
            elif src[i + 1] == "\n":
                i += 2
            else:
                cur().pieces.append(("lit", src[i + 1], True))
                i += 2
        elif c == "'":
            j = src.find("'", i + 1)
            if j < 0:
                raise ShellSyntaxError("no closing quote")
            cur().pieces.append(("lit", src[i + 1:j], True))
            i = j + 1
        elif c == '"':
            i = _lex_double(src, i + 1, cur)
        elif c == "$":
            i = _lex_dollar(src, i, cur(), quoted=False)
        elif c == "`":
            i = _lex_backtick(src, i, cur(), quoted=False)
        elif c == "~" and w is None and (i + 1 >= n or src[i + 1] in "/ \t\n;&|<>"):
            cur().pieces.append(("var", "HOME", True))
            i += 1
        else:
            cur().pieces.append(("lit", c, False))
            i += 1
    end_word()
    return tokens


@dataclass
class Result:
    stdout: bytes = b""
    stderr: bytes = b""
    status: int = 0


# a command: (argv, stdin) -> Result
Command = Callable[[list[str], bytes], Result]


class Shell:
    """Runs command lines against ``run_command``; records every simple command in ``executed``."""

    def __init__(self, run_command: Command, files: dict[str, bytes], env: dict[str, str] | None = None,
                 max_depth: int = 8):
        self.run_command = run_command
        self.files = files
        self.vars: dict[str, str] = {"HOME": "/", "PATH": "/system/bin:/system/xbin", "IFS": " \t\n"}
        self.vars.update(env or {})
        self.status = 0
        self.executed: list[tuple[str, ...]] = []
        self.max_depth = max_depth
        self._depth = 0

    def run(self, line: str, stdin: bytes = b"") -> Result:
        """Run one command line; stdout and stderr as a plain ``shell:`` stream has them."""
        try:
            commands = parse(line)
        except ShellSyntaxError as err:
            self.status = 2 if "syntax" in str(err) else 1
            return Result(stderr=f"/system/bin/sh: {err}\n".encode(), status=self.status)
        out, err = bytearray(), bytearray()
        before = ";"  # the connector before the current pipeline
        for pipeline, conn in commands:
            run = before not in ("&&", "||") or (before == "&&") == (self.status == 0)
            before = conn
            if not run:
                continue
            res = self._pipeline(pipeline, stdin)
            out += res.stdout
            err += res.stderr
            if res.status == -1:  # exit
                break
        return Result(bytes(out), bytes(err), self.status)

    def _pipeline(self, pipeline: Pipeline, stdin: bytes) -> Result:
        data, err = stdin, bytearray()
        res = Result()
        for cmd in pipeline:
            res = self._simple(cmd, data)
            data = res.stdout
            err += res.stderr
        return Result(data, bytes(err), res.status)

    def _expand(self, word: Word) -> list[str]:
        """Fields of one word after expansion (unquoted expansions are split on IFS)."""
        fields: list[str] = []
        cur: list[str] = []
        has = False
        ifs = self.vars.get("IFS", " \t\n")
        for kind, value, quoted in word.pieces:
            if kind == "lit":
                cur.append(value)
                has = has or quoted or bool(value)
                continue
            text = self._value(kind, value)
            if quoted:
                cur.append(text)
                has = True
                continue
            parts = re.split("[" + re.escape(ifs) + "]+", text) if ifs else [text]
            if text and text[0] in ifs and (cur or has):
                fields.append("".join(cur))
                cur, has = [], False
            parts = [p for p in parts if p != ""] if ifs else parts
            for idx, p in enumerate(parts):
                if idx > 0:
                    fields.append("".join(cur))
                    cur = []
                cur.append(p)
                has = True
            if text and text[-1] in ifs and parts:
                fields.append("".join(cur))
                cur, has = [], False
        if cur or has:
            fields.append("".join(cur))
        return fields

    def _value(self, kind: str, value: str) -> str:
        if kind == "var":
            if value == "?":
                return str(self.status)
            if value == "$":
                return "4242"
            if value in ("#", "@", "*") or value.isdigit():
                return "0" if value == "#" else ("/system/bin/sh" if value == "0" else "")
            return self.vars.get(value, "")
        if self._depth >= self.max_depth:
            return ""
        self._depth += 1
        try:
            res = self.run(value)
        finally:
            self._depth -= 1
        return res.stdout.decode("utf-8", "replace").rstrip("\n")

    def _simple(self, cmd: Simple, stdin: bytes) -> Result:
        argv: list[str] = []
        assigns: list[tuple[str, str]] = []
        for w in cmd.words:
            first = w.pieces[0] if w.pieces else None
            if not argv and first is not None and first[0] == "lit" and not first[2]:
                m = _ASSIGN.match(first[1])
                if m:
                    rest = Word([("lit", first[1][m.end():], True), *w.pieces[1:]])
                    assigns.append((m.group(1), "".join(self._expand(rest))))
                    continue
            argv.extend(self._expand(w))
        stdout_to = None
        append = False
        drop_err = False
        err_to_out = False
        for r in cmd.redirects:
            target = " ".join(self._expand(r.target))
            if r.op == "<":
                if target not in self.files:
                    self.status = 1
                    return Result(stderr=f"/system/bin/sh: can't open {target}: No such file or directory\n".encode(),
                                  status=1)
                stdin = self.files[target]
            elif r.op == ">&":
                err_to_out = err_to_out or (r.fd == 2 and target == "1")
            elif r.fd == 2:
                drop_err = True
                if target != "/dev/null":
                    self.files[target] = b""
            else:
                stdout_to, append = target, r.op == ">>"
        if not argv:
            for k, v in assigns:
                self.vars[k] = v
            self.status = 0
            return Result()
        self.executed.append(tuple(argv))
        if argv[0] == "exit":
            self.status = int(argv[1]) if len(argv) > 1 and argv[1].isdigit() else self.status
            return Result(status=-1)
        res = self.run_command(argv, stdin)
        self.status = res.status
        out, err = res.stdout, res.stderr
        if drop_err and not err_to_out:
            err = b""
        if stdout_to is not None:
            if stdout_to != "/dev/null":
                self.files[stdout_to] = (self.files.get(stdout_to, b"") if append else b"") + out
            out = b""
        return Result(out, err, res.status)


__all__ = ["Result", "Shell", "ShellSyntaxError", "parse"]
