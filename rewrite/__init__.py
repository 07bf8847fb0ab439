"""video-rewrite: Video Rewrite (Bregler, Covell & Slaney, SIGGRAPH 1997) as a library and a service.

Data flows one way, one module (or subpackage) per pipeline stage::

    media      probe / decode / encode / load audio                (rewrite.media)
    audio      MFCC + HMM phoneme segmentation -> Segmentation      (rewrite.audio)
    face       landmarks, head pose M, lip shape -> FaceTrack       (rewrite.face)
    subject    triphone-clip database of the footage -> Subject     (rewrite.subject)
    select     DP over alpha*D_p + (1-alpha)*D_s -> Selection       (rewrite.select)
    timing     stretch clips onto the new phone boundaries -> MouthPlan (rewrite.timing)
    composite  warp + blend mouths into background frames -> mp4    (rewrite.composite)

``rewrite.pipeline`` chains them; ``rewrite.cli`` and ``app`` (the HTTP service) call the pipeline.
"""

__version__ = "0.1.0"
