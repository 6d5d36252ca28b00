"""The `virdas` command line: one module per subcommand."""
