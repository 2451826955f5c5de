"""umi2robot: UMI sessions → robot training data; the shared core and the CLI."""
