"""Sub-commands of the ``flatmpc`` CLI, one module each (``add_parser`` + ``run``)."""
