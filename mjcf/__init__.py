"""synergait.mjcf"""
