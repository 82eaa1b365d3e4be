"""One module per `chocaff` subcommand; each defines `register(app)`."""
