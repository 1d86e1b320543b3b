"""The ``cslam-hil`` command: the one place where drivers are wired to the runtime."""
