"""Development-only tools, kept out of the runtime wheel.

Corpus readers (:mod:`tools.corpus`), the synthetic training corpus (:mod:`tools.synth`), the phone
HMM training recipe (:mod:`tools.train`), the letter-to-sound training (:mod:`tools.g2p_train`)
and the Sphinx model's phone bigram (:mod:`tools.sphinx_bigram`).
They make the shipped models and feed the tests and benchmarks; the library never imports them.
Run them from a checkout: ``python -m tools.train --out models/acoustic``.
"""
