"""curio.reference: the executable specification in plain NumPy, one learner at a time.

Readable first: loops where loops are clearer, float64 throughout. The tests compare `curio.core`
against it; `curio.core` never imports it.
"""
