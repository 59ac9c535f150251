"""synergait.hardware"""
