"""Parameters: declared beside the code that uses them, one table for every consumer."""
