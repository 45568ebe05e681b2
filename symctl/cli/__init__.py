"""The ``symctl`` command line: a click group and one thin module per subcommand."""
