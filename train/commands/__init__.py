"""The commands of ``obsgym``: one module per command, each with its builder and its action.

Every module exposes ``NAME``, ``add_parser(sub)`` (the command's options on an ``argparse``
sub-parser; shared option groups come from :mod:`train.commands.options`) and ``run(args)`` (the
command itself, returning the exit status). :mod:`train.cli` only dispatches. A command whose work
needs an optional extra checks it first (:func:`train.commands.extras.require_extra`) and says which
extra to install.
"""
