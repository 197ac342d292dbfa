"""One module per ``telesdm`` subcommand: its settings dataclass and its ``main(cfg) -> int``."""
