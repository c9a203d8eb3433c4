"""Copies of the top-level experiments/ and configs/, placed here when a wheel is built
(see ``hrijax.runner.registry``); empty in a source checkout."""
