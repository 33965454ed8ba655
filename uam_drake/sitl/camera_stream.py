"""The SITL camera: the newest published frame as an MJPEG stream over HTTP,
the format IP cameras serve and ``cv2.VideoCapture`` reads (OpenCV's FFmpeg
backend, FFmpeg's ``mpjpeg`` demuxer).

``GET /stream.mjpg`` answers ``multipart/x-mixed-replace; boundary=frame``
and then sends every new frame as a JPEG part (``Content-Type`` and
``Content-Length`` headers, as FFmpeg's demuxer wants them);
``GET /snapshot.jpg`` the newest frame once. A frame is JPEG-encoded once,
lazily, when the first client asks for it, so publishing with nobody
watching costs a copy. A client that reads slowly skips frames: it always
gets the newest.
"""

import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np

BOUNDARY = b"frame"
STREAM_PATH = "/stream.mjpg"
SNAPSHOT_PATH = "/snapshot.jpg"


class _FrameStore:
    """The newest frame and its JPEG, shared by publisher and clients."""

    def __init__(self, quality: int):
        self.quality = int(quality)
        self.cond = threading.Condition()
        self.index = 0
        self.frame = None
        self.jpeg = None
        self.jpeg_index = -1
        self.closed = False

    def publish(self, image: np.ndarray):
        image = np.asarray(image)
        if image.dtype != np.uint8:
            raise ValueError(f"expected a uint8 image, got {image.dtype}")
        if image.ndim == 3 and image.shape[2] == 4:
            bgr = cv2.cvtColor(image, cv2.COLOR_RGBA2BGR)
        elif image.ndim == 3 and image.shape[2] == 3:
            bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
        elif image.ndim == 2:
            bgr = image.copy()
        else:
            raise ValueError(f"expected an H×W, H×W×3 (RGB) or H×W×4 (RGBA) "
                             f"image, got shape {image.shape}")
        with self.cond:
            self.frame = bgr
            self.index += 1
            self.cond.notify_all()

    def wait_jpeg(self, after: int, timeout: float):
        """(index, jpeg bytes) of the newest frame newer than ``after``, or
        None on timeout or close."""
        with self.cond:
            if not self.cond.wait_for(
                    lambda: self.closed or self.index > after, timeout):
                return None
            if self.closed:
                return None
            if self.jpeg_index != self.index:
                ok, data = cv2.imencode(
                    ".jpg", self.frame,
                    [cv2.IMWRITE_JPEG_QUALITY, self.quality])
                if not ok:
                    return None
                self.jpeg, self.jpeg_index = data.tobytes(), self.index
            return self.jpeg_index, self.jpeg

    def close(self):
        with self.cond:
            self.closed = True
            self.cond.notify_all()


class _Handler(BaseHTTPRequestHandler):
    server_version = "uam-drake-sitl-camera/1.0"
    store: _FrameStore = None  # set on the per-server subclass

    def log_message(self, format, *args):  # quiet
        pass

    def do_GET(self):
        path = self.path.split("?", 1)[0]
        if path == STREAM_PATH:
            self._stream()
        elif path == SNAPSHOT_PATH:
            got = self.store.wait_jpeg(0, timeout=2.0)
            if got is None:
                self.send_error(HTTPStatus.SERVICE_UNAVAILABLE,
                                "no frame published yet")
                return
            self.send_response(HTTPStatus.OK)
            self.send_header("Content-Type", "image/jpeg")
            self.send_header("Content-Length", str(len(got[1])))
            self.end_headers()
            self.wfile.write(got[1])
        elif path == "/":
            body = (f'<html><body><img src="{STREAM_PATH}"></body></html>'
                    ).encode()
            self.send_response(HTTPStatus.OK)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)
        else:
            self.send_error(HTTPStatus.NOT_FOUND)

    def _stream(self):
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "multipart/x-mixed-replace; "
                         "boundary=" + BOUNDARY.decode())
        self.send_header("Cache-Control", "no-cache, private")
        self.send_header("Pragma", "no-cache")
        self.send_header("Connection", "close")
        self.end_headers()
        last = 0
        try:
            while True:
                got = self.store.wait_jpeg(last, timeout=0.5)
                if got is None:
                    if self.store.closed:
                        return
                    continue
                last, jpeg = got
                self.wfile.write(
                    b"--" + BOUNDARY + b"\r\nContent-Type: image/jpeg\r\n"
                    + b"Content-Length: " + str(len(jpeg)).encode()
                    + b"\r\n\r\n" + jpeg + b"\r\n")
                self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError, OSError):
            return  # the client left


class MjpegServer:
    """An MJPEG-over-HTTP server of the newest published frame.

    Args:
        host: address to bind (loopback by default).
        port: TCP port; 0 picks a free one.
        quality: JPEG quality (0–100).

    Attributes: ``url`` (the stream, ``http://host:port/stream.mjpg``),
    ``snapshot_url``, ``port``. ``publish(image)`` is thread-safe;
    ``start()``/``stop()`` or a ``with`` block run the server thread.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0,
                 quality: int = 95):
        self._store = _FrameStore(quality)
        handler = type("Handler", (_Handler,), {"store": self._store})
        self._httpd = ThreadingHTTPServer((host, int(port)), handler)
        self._httpd.daemon_threads = True
        self.host, self.port = self._httpd.server_address[:2]
        self.url = f"http://{self.host}:{self.port}{STREAM_PATH}"
        self.snapshot_url = f"http://{self.host}:{self.port}{SNAPSHOT_PATH}"
        self._thread = None

    @property
    def frames_published(self) -> int:
        return self._store.index

    def publish(self, image: np.ndarray):
        """Publishes a frame: H×W×4 RGBA (Drake's ImageRgba8U ``data``),
        H×W×3 RGB or H×W gray, uint8."""
        self._store.publish(image)

    def start(self):
        if self._thread is None:
            self._thread = threading.Thread(
                target=self._httpd.serve_forever, kwargs=dict(
                    poll_interval=0.1), daemon=True, name="mjpeg-server")
            self._thread.start()
        return self

    def stop(self):
        self._store.close()
        if self._thread is not None:
            self._httpd.shutdown()
            self._thread.join(timeout=2.0)
            self._thread = None
        self._httpd.server_close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
