"""synergait.learning"""
