"""Domain-specific parts of ilc_opt."""
