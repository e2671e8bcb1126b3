"""Run directories, sweeps, experiment sets and reports."""
