"""Face analysis (stage 2): landmarks, head pose M and lip shape of every frame of footage.

``track_video(path, mouth_images=...)`` returns a :class:`FaceTrack`; the reference space the
mouth images and M refer to is defined in :mod:`rewrite.face.reference`. See ``docs/face.md``.
"""

from rewrite.face.reference import MOUTH_BOX, MOUTH_SIZE, REFERENCE_IOD, REFERENCE_SIZE
from rewrite.face.facetrack import FaceTrack, Status
from rewrite.face.track import track_video

__all__ = ["MOUTH_BOX", "MOUTH_SIZE", "REFERENCE_IOD", "REFERENCE_SIZE", "FaceTrack", "Status", "track_video"]
