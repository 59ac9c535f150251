"""synergait.controllers"""
