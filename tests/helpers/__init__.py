"""Code the tests share: reference implementations, phantoms, file makers, workflow steps."""
