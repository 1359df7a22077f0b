"""Friction and gravity identification (paper Sec. 5.3, App. B) and the experiment generator."""
