"""Driving the robots: the Create Open Interface, serial links, and a pure-software link."""
