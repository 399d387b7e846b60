"""The virtual device's sh parses command lines as Android's sh does, so quoting mistakes
have their real effect (a second command runs) instead of being hidden."""

from __future__ import annotations

import shlex

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from environments.phone.adbd.sh import Result, Shell


def make_shell():
    files = {}

    def run(argv, stdin):
        if argv[0] == "echo":
            return Result((" ".join(argv[1:]) + "\n").encode())
        if argv[0] == "cat":
            return Result(stdin)
        if argv[0] in ("true", "false"):
            return Result(status=int(argv[0] == "false"))
        return Result(stderr=f"/system/bin/sh: {argv[0]}: not found\n".encode(), status=127)

    return Shell(run, files), files


@pytest.mark.parametrize("line, argvs, out", [
    ("echo a b", [("echo", "a", "b")], "a b\n"),
    ("echo 'a;b' \"c|d\"", [("echo", "a;b", "c|d")], "a;b c|d\n"),
    ("echo a; echo b", [("echo", "a"), ("echo", "b")], "a\nb\n"),
    ("echo a\necho b", [("echo", "a"), ("echo", "b")], "a\nb\n"),
    ("false && echo no || echo yes", [("false",), ("echo", "yes")], "yes\n"),
    ("true || echo no", [("true",)], ""),
    ("echo $(echo x) `echo y`", [("echo", "x"), ("echo", "y"), ("echo", "x", "y")], "x y\n"),
    ("X='1  2'; echo $X \"$X\"", [("echo", "1", "2", "1  2")], "1 2 1  2\n"),
    ("echo \\; \\$HOME '$HOME' \"$HOME\"", [("echo", ";", "$HOME", "$HOME", "/")], "; $HOME $HOME /\n"),
    ("echo a # comment; echo b", [("echo", "a")], "a\n"),
    ("echo a | cat", [("echo", "a"), ("cat",)], "a\n"),
    ("echo hi > /f && cat < /f", [("echo", "hi"), ("cat",)], "hi\n"),
    ("echo \"\" ''", [("echo", "", "")], " \n"),
])
def test_parses_like_sh(line, argvs, out):
    sh, _ = make_shell()
    res = sh.run(line)
    assert sh.executed == argvs
    assert res.stdout.decode() == out


def test_unknown_command_and_syntax_errors_answer_like_android_sh():
    sh, _ = make_shell()
    assert sh.run("foo bar").stderr == b"/system/bin/sh: foo: not found\n"
    assert sh.status == 127
    for bad in ("echo 'open", "echo a;;", "(echo a)", "&& echo", "echo a |", "if true; then echo; fi"):
        res = sh.run(bad)
        assert res.status != 0 and res.stderr.startswith(b"/system/bin/sh: "), bad
    assert sh.executed == [("foo", "bar")]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.text(st.characters(codec="utf-8", exclude_characters="\0"), max_size=20), min_size=1, max_size=4))
def test_shlex_quoted_words_arrive_as_one_argument_each(words):
    """Whatever the words, quoting them makes exactly one command with exactly those arguments."""
    sh, _ = make_shell()
    sh.run("echo " + " ".join(shlex.quote(w) for w in words))
    assert sh.executed == [("echo", *words)]
