"""Adapting CANDIDE-3 to annotated faces: landmark files, the iBUG-68 ↔
CANDIDE-3 correspondence, and the landmark fit behind ``glaam fit``."""
