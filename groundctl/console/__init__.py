"""The Textual operator console (``groundctl console``)."""
