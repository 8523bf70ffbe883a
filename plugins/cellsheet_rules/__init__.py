"""The built-in rules of cellsheet: the paper's model, one plugin per term.

They are found through the ``cellsheet.rules`` entry-point group, exactly like a third-party
package's rules; a scene enables them by name under ``[rules.NAME]``.
"""
