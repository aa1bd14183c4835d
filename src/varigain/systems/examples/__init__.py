"""Shipped systems beyond arms, each a plain Python file a user could have written.

Their parameters are illustrative values chosen for these examples, not a product's data.
"""
