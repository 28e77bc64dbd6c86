"""Sub-commands of `neo-flight`, one module each."""
