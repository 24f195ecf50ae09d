"""What a person reads: figures, the report page, the verdict's sentences."""
