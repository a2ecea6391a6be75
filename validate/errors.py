"""Errors of the validator that the command line reports as one clear line."""


class ValidationError(ValueError):
    """A dataset or result file cannot be used; the message names the file and the field."""
