"""The exception of the digital rig that a user can act on (the host's CLI prints it as one line,
like flaplab.errors.FlaplabError): a missing native build, a bad rig file, a closed device."""


class SimError(Exception):
    """What is wrong and, where it helps, what to do."""
