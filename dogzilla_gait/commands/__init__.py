"""The command layer: one module per PC-side command of :mod:`dogzilla_gait.cli`, each a
``configure_<name>(parser)`` and a ``run_<name>(args) -> int`` that turns the parsed
arguments into typed values and calls the library.

Only these modules (with the registry, the argparse helpers of
:mod:`dogzilla_gait.arguments` and the robot-side command modules of ``deploy``) take an
``argparse.Namespace``; library functions take plain values and dataclasses.
"""
