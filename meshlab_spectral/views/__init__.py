"""Looking at segmentations: :mod:`.render` draws headless pictures with
matplotlib (the optional ``render`` extra). Modules here may import the core,
the host layer and their own optional viewers, imported inside the functions
that use them; they never change the caller's plotting backend for good.
"""
