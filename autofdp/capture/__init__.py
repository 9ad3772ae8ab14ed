"""Capture: FAP streams from a video of a face (performance-driven animation).

The encoder half of MPEG-4 facial animation: a performer's face in, FAPs out, to replay on any
labelled mesh. One module per concept, lowest first:

- :mod:`autofdp.capture.footage`: ``open_video(path) -> (VideoInfo, frames)`` (imageio-ffmpeg).
- :mod:`autofdp.capture.tracking`: ``FaceTracker`` (the face mesh run on the last frame's crop,
  re-detected when lost), ``track_frames -> LandmarkTrack``.
- :mod:`autofdp.capture.pose`: the performer's neutral (``NeutralFace``: mean shape, face frame,
  FAPU), head poses as a similarity fit to it, and FAPs 48-50.
- :mod:`autofdp.capture.expression`: expression FAPs in the head's frame, relative to the
  neutral (``autofdp/data/capture_landmarks.csv``), and the gaze from the iris.
- :mod:`autofdp.capture.smoothing`: the One Euro filter, per FAP, over the masked frames.
- :mod:`autofdp.capture.take`: ``capture_video(path, CaptureOptions) -> Take`` (the stream, the
  landmarks, the neutral): the orchestration the CLI's ``autofdp capture`` runs.
"""
