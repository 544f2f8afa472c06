"""Speech: the dog tells its handler what it sees and what it is doing (issue 23).

- ``utterance``: one message and its contract (``milo guide --json``'s ``speech``, the ``/speech`` topic);
- ``phrasing``: clock-face directions, distances for speech, faults and the D-pad's acknowledgements in words;
- ``layout``: junctions, bends, dead ends and narrowing from the fused BEV's walkable layer;
- ``scene``: obstacles and tracked people worth a message;
- ``planner``: what to say and when (priorities, rate limits, no repeats), deterministic;
- ``engines`` and ``audio``: text, espeak-ng and Piper behind one interface, the sound device, WAV files;
- ``speaker``: the runtime sink that runs the planner and the voice on threads of their own.

Nothing is imported here, so ``import milo.speech.phrasing`` stays light (no OpenCV, no engine).
"""
