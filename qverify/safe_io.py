"""Bounded reading and safe writing of the files the command line touches.

Reading (:func:`read_text_file`): a size limit is checked before anything is parsed; the bytes
must be UTF-8 (a byte-order mark, UTF-16, Latin-1, binary data or a NUL byte each get a
message naming the line and column); folders, devices and other non-files are refused.

Writing (:class:`OutputPlan`): every output path is validated before any check runs (writable,
not a folder or device, distinct from every input and from every other output); each file is
then written atomically (a temporary file in the same folder, flushed, then renamed over the
target), so a failed write never leaves a half-written file and never destroys the previous
one. Replacing an existing file is announced on one line.

The limits are documented in ``docs/cli.md``.
"""

from __future__ import annotations

import os
import select
import stat
import tempfile
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from qverify.errors import QverifyError

__all__ = [
    "InputFileError",
    "OutputError",
    "OutputPlan",
    "MAX_GAINS_FILE_BYTES",
    "MAX_URDF_FILE_BYTES",
    "MESSAGE_VALUE_CHARS",
    "atomic_write",
    "atomic_write_text",
    "clip",
    "name_list",
    "quote",
    "decode_utf8",
    "has_byte_order_mark",
    "read_text_file",
]

MAX_GAINS_FILE_BYTES = 256 * 1024
"""A gains.yaml is a few kilobytes; 256 KiB is a hundred times the largest example."""

MAX_URDF_FILE_BYTES = 8 * 1024 * 1024
"""Real arm URDFs are tens of kilobytes (meshes are separate files); 8 MiB leaves room for
generated files with inline geometry."""

PIPE_TIMEOUT_S = 30.0
"""A gains file given as a pipe (``<(...)``, ``/dev/stdin``) must end within this time."""

MESSAGE_VALUE_CHARS = 60
"""A value echoed in a message is cut to this many characters."""

MAX_NAME_BYTES = 255  # the longest file name (one path component) common file systems take

MAX_PATH_BYTES = 4096 - 32
"""The longest output path, absolute and encoded: Linux's PATH_MAX (4096 bytes, with its NUL)
less room for the name of the temporary file written beside the target."""


class InputFileError(QverifyError, ValueError):
    """An input file cannot be read as text: missing, a folder, too large, not UTF-8."""

    def __init__(self, message: str, file: str = "", line: int | None = None):
        self.file, self.line, self.detail = file, line, message
        where = file if line is None else f"{file}:{line}"
        super().__init__(f"{where}: {message}" if where else message)


class OutputError(QverifyError, ValueError):
    """An output path cannot be written, or would overwrite an input or another output."""


def clip(text: str, limit: int = MESSAGE_VALUE_CHARS) -> str:
    """``text`` cut to ``limit`` characters, with the full length said when it was cut."""
    text = str(text)
    if len(text) <= limit:
        return text
    return f"{text[: limit - 1]}… ({len(text)} characters)"


def quote(text: str, limit: int = MESSAGE_VALUE_CHARS) -> str:
    """``repr(text)``, cut to ``limit`` characters, the full length said after the quote."""
    text = str(text)
    if len(text) <= limit:
        return repr(text)
    return f"{text[: limit - 1]!r}… ({len(text)} characters)"


MESSAGE_LIST_ITEMS = 24
"""A list of valid choices echoed in a message shows at most this many, then how many more."""


def name_list(names: Iterable[str], limit: int = MESSAGE_LIST_ITEMS) -> str:
    """``['a', 'b', … and 7 more]``: the valid choices of a message, each name cut to 40
    characters and the list to ``limit`` names, so that the line keeps them within its
    length limit (the value that was wrong is cut by :func:`quote` before them)."""
    names = list(names)
    shown = ", ".join(quote(name, 40) for name in names[:limit])
    more = f", … and {len(names) - limit} more" if len(names) > limit else ""
    return f"[{shown}{more}]"


def _line_column(text: str, index: int) -> tuple[int, int]:
    line = text.count("\n", 0, index) + 1
    column = index - (text.rfind("\n", 0, index) + 1) + 1
    return line, column


def decode_utf8(data: bytes, file: str = "") -> str:
    """The text of ``data`` (UTF-8, an optional UTF-8 byte-order mark is dropped).

    Raises :class:`InputFileError` for UTF-16/UTF-32 (byte-order marks or NUL bytes), for bytes
    that are not UTF-8 (naming the line, the column and the byte), and for NUL bytes.
    """
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        kind = "UTF-32" if data.startswith((b"\xff\xfe\x00\x00", b"\x00\x00\xfe\xff")) else "UTF-16"
        raise InputFileError(
            f"the file is {kind} (it starts with a {kind} byte-order mark); save it as UTF-8",
            file,
            1,
        )
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        nul = data.find(b"\x00")
        if 0 <= nul < exc.start and data.count(0) * 3 > len(data):
            # UTF-16 without a byte-order mark: its first NUL, not a later non-ASCII character
            prefix = data[:nul].decode("utf-8")
            line, column = _line_column(prefix, len(prefix))
            raise InputFileError(
                f"column {column}: a NUL byte; it looks like UTF-16 or binary data: save it as "
                "UTF-8 text",
                file,
                line,
            ) from None
        good = data[: exc.start].decode("utf-8", errors="replace")
        line, column = _line_column(good, len(good))
        byte = data[exc.start]
        hint = (
            "is the file Latin-1 or Windows-1252? save it as UTF-8"
            if 0x80 <= byte
            else "save it as UTF-8"
        )
        if b"\x00" in data[:4096]:
            hint = "it looks like UTF-16 or binary data; save it as UTF-8 text"
        raise InputFileError(
            f"column {column}: byte 0x{byte:02x} is not UTF-8 ({hint})", file, line
        ) from None
    nul = text.find("\x00")
    if nul >= 0:
        line, column = _line_column(text, nul)
        every_other = text.count("\x00") * 3 > len(text)
        hint = (
            "it looks like UTF-16 or binary data: save it as UTF-8 text"
            if every_other
            else "a text file holds none: remove it"
        )
        raise InputFileError(f"column {column}: a NUL byte; {hint}", file, line)
    return text


def has_byte_order_mark(path: str | Path) -> bool:
    """Whether the regular file ``path`` starts with a UTF-8 byte-order mark (which
    :func:`decode_utf8` drops; a rewrite of the file puts it back)."""
    try:
        with open(path, "rb") as stream:
            return stream.read(3) == b"\xef\xbb\xbf"
    except (OSError, ValueError):
        return False


def read_text_file(path: str | Path, limit: int, what: str = "file") -> str:
    """Read ``path`` as UTF-8 text of at most ``limit`` bytes (see :func:`decode_utf8`).

    The size is checked before the text is read (and at most ``limit + 1`` bytes are read
    from a pipe). Raises :class:`InputFileError` naming the file.
    """
    name = str(path)
    try:
        info = os.stat(name)
    except FileNotFoundError:
        raise InputFileError(f"{what} not found", name) from None
    except OSError as exc:
        raise InputFileError(f"cannot read the {what} ({exc.strerror})", name) from None
    except ValueError:  # a NUL character in the path
        raise InputFileError(f"a path cannot hold a NUL character; expected a {what}") from None
    if stat.S_ISDIR(info.st_mode):
        raise InputFileError(f"is a folder, not a {what}", name)
    if stat.S_ISREG(info.st_mode) and info.st_size > limit:
        raise InputFileError(
            f"the {what} has {info.st_size} bytes; the limit is {limit} bytes "
            f"({limit // 1024} KiB), see docs/cli.md",
            name,
        )
    if not (stat.S_ISREG(info.st_mode) or stat.S_ISFIFO(info.st_mode)):
        # A character device (/dev/zero) would never end; a socket cannot be opened.
        raise InputFileError(f"is not a regular file (a device or socket); expected a {what}", name)
    try:
        if stat.S_ISFIFO(info.st_mode):
            data = _read_pipe(name, limit, what)
        else:
            with open(name, "rb") as stream:
                data = stream.read(limit + 1)
    except OSError as exc:
        raise InputFileError(f"cannot read the {what} ({exc.strerror})", name) from None
    if len(data) > limit:
        raise InputFileError(
            f"the {what} has more than {limit} bytes ({limit // 1024} KiB), see docs/cli.md",
            name,
        )
    return decode_utf8(data, name)


def _read_pipe(name: str, limit: int, what: str) -> bytes:
    """Up to ``limit + 1`` bytes from a named pipe, within PIPE_TIMEOUT_S: opened without
    blocking, so that a pipe nobody writes to reads as empty instead of hanging."""
    handle = os.open(name, os.O_RDONLY | os.O_NONBLOCK)
    try:
        chunks: list[bytes] = []
        total = 0
        deadline = time.monotonic() + PIPE_TIMEOUT_S
        while total <= limit:
            left = deadline - time.monotonic()
            ready, _, _ = select.select([handle], [], [], max(0.0, left))
            if not ready:
                raise InputFileError(
                    f"the {what} is a pipe that sent no end within {PIPE_TIMEOUT_S:g} s", name
                )
            try:
                chunk = os.read(handle, min(65536, limit + 1 - total))
            except BlockingIOError:
                continue
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        return b"".join(chunks)
    finally:
        os.close(handle)


# ------------------------------------------------------------------------------- writing


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path: str | Path, write: Callable[[Path], object]) -> bool:
    """Call ``write(temporary_path)``, then rename the temporary file onto ``path``.

    The temporary file sits in the target's folder (so the rename is atomic), is flushed to
    disk before the rename and removed if anything fails; the previous file at ``path``, if
    any, stays intact until the rename. A symbolic link at ``path`` is kept and its target is
    replaced. Returns whether an existing file was replaced. Raises :class:`OutputError`.
    """
    try:
        target = Path(os.path.realpath(path))
        existed = target.exists()
        mode = stat.S_IMODE(target.stat().st_mode) if existed else 0o666 & ~_umask()
        target.parent.mkdir(parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(prefix=".qverify-", suffix=".tmp", dir=target.parent)
        os.close(handle)
    except OSError as exc:
        raise OutputError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
    try:
        write(Path(temporary))
        with open(temporary, "rb+") as stream:
            os.fsync(stream.fileno())
        os.chmod(temporary, mode)
        os.replace(temporary, target)
    except OSError as exc:
        kept = " (the existing file is unchanged)" if existed else ""
        raise OutputError(f"cannot write {str(path)!r}: {exc.strerror or exc}{kept}") from None
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)
    return existed


def atomic_write_text(path: str | Path, text: str) -> bool:
    """Write ``text`` (UTF-8) to ``path`` atomically; see :func:`atomic_write`.

    A file name that is not UTF-8 reaches Python as lone surrogates (``g\\udcff.yaml``); those
    are written as the same backslash escape that qverify's messages show, so the document
    stays valid UTF-8 and names the file as the terminal does.
    """
    data = text.encode("utf-8", errors="backslashreplace")
    return atomic_write(path, lambda temporary: temporary.write_bytes(data))


def _same_file(a: str, b: str) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


class OutputPlan:
    """The files one command will write, validated before any work starts.

    ``inputs`` are the files the command reads (gains files, URDFs); an output may be none of
    them. :meth:`add` validates one output and raises :class:`OutputError` with the option that
    named it; :meth:`write_text` and :meth:`write_with` write atomically and announce a replaced
    file through ``notify`` (one line; the CLI prints it on stderr). ``checkpoint`` is called
    before any file is replaced; it raises to stop the writes (the CLI raises there an
    interruption whose exception was swallowed on its way up).
    """

    def __init__(
        self,
        inputs: Iterable[str | Path],
        notify: Callable[[str], None] | None = None,
        checkpoint: Callable[[], None] | None = None,
    ):
        self.inputs = [str(p) for p in inputs]
        self.notify = notify
        self.checkpoint = checkpoint
        self._outputs: dict[str, str] = {}  # real path -> option that named it

    def add(
        self, path: str | Path, option: str, *, replaces_input: str | Path | None = None
    ) -> Path:
        """Validate the output ``path`` named by ``option``; raises :class:`OutputError`.

        ``replaces_input``: the one input this output may replace, when the user asked for it
        by name (``tune --in-place``); the output must then be that input, and every other
        input is still refused.
        """
        name = str(path)
        if replaces_input is not None and not _same_file(name, str(replaces_input)):
            raise OutputError(
                f"{option}: expected the input file {quote(str(replaces_input), 120)}, "
                f"found {quote(name, 120)}"
            )
        others = [
            source
            for source in self.inputs
            if replaces_input is None or not _same_file(source, str(replaces_input))
        ]
        if not name.strip():
            raise OutputError(f"{option}: expected a file path, found an empty text")
        shown = quote(name, 120)
        for part in Path(name).parts:
            if len(os.fsencode(part)) > MAX_NAME_BYTES:
                raise OutputError(
                    f"{option} {shown}: a file name is at most {MAX_NAME_BYTES} bytes"
                )
        if "\x00" in name:
            raise OutputError(f"{option}: a path cannot hold a NUL character")
        try:
            length = len(os.fsencode(os.path.abspath(name)))
        except (OSError, ValueError) as exc:  # a deleted working folder
            reason = getattr(exc, "strerror", None) or exc
            raise OutputError(f"{option} {shown}: {reason}") from None
        if length > MAX_PATH_BYTES:
            raise OutputError(
                f"{option} {shown}: the path is {length} bytes long (absolute); the longest "
                f"path the system takes is {MAX_PATH_BYTES} bytes (PATH_MAX)"
            )
        try:
            real = os.path.realpath(name)
            exists = os.path.lexists(name)
            info = os.stat(real) if os.path.exists(real) else None
        except (OSError, ValueError) as exc:
            reason = getattr(exc, "strerror", None) or exc
            raise OutputError(f"{option} {shown}: {reason}") from None
        if exists and info is None:
            raise OutputError(f"{option} {shown}: a symbolic link to nothing ({real!r})")
        if info is not None:
            if stat.S_ISDIR(info.st_mode):
                raise OutputError(f"{option} {shown} is a folder; expected a file path")
            if not stat.S_ISREG(info.st_mode):
                raise OutputError(
                    f"{option} {shown} is not a regular file (a device, pipe or socket); "
                    "write to a file"
                )
            for source in others:
                if _same_file(real, source):
                    raise OutputError(
                        f"{option} {shown} is the input file {quote(source, 120)}; "
                        "qverify never writes onto an input"
                    )
            if not os.access(real, os.W_OK):
                raise OutputError(f"{option} {shown} is read-only")
        for source in others:
            if os.path.realpath(source) == real:
                raise OutputError(
                    f"{option} {shown} is the input file {quote(source, 120)}; "
                    "qverify never writes onto an input"
                )
        if real in self._outputs:
            raise OutputError(
                f"{option} {shown} is also written by {self._outputs[real]}; "
                "give each output its own path"
            )
        try:
            self._check_folder(Path(real).parent, option, shown)
        except OSError as exc:  # ENAMETOOLONG, ELOOP, EACCES while looking up the folder
            raise OutputError(f"{option} {shown}: {exc.strerror or exc}") from None
        self._outputs[real] = option
        return Path(name)

    @staticmethod
    def _check_folder(folder: Path, option: str, shown: str) -> None:
        """The first existing ancestor of ``folder`` must be a folder we can create files in."""
        ancestor = folder
        while not ancestor.exists():
            if ancestor.is_symlink():
                raise OutputError(f"{option} {shown}: {str(ancestor)!r} is a broken link")
            ancestor = ancestor.parent
        if not ancestor.is_dir():
            raise OutputError(f"{option} {shown}: {str(ancestor)!r} is a file, not a folder")
        try:
            handle, probe = tempfile.mkstemp(prefix=".qverify-probe-", dir=ancestor)
            os.close(handle)
            os.unlink(probe)
        except OSError as exc:
            raise OutputError(
                f"{option} {shown}: cannot create files in {str(ancestor)!r} "
                f"({exc.strerror or exc})"
            ) from None

    def _announce(self, path: str | Path, replaced: bool) -> None:
        if replaced and self.notify is not None:
            self.notify(f"qverify: replaced the existing file {str(path)}")

    def write_text(self, path: str | Path, text: str) -> None:
        if self.checkpoint is not None:
            self.checkpoint()
        self._announce(path, atomic_write_text(path, text))

    def write_all(self, writes: list[tuple[str | Path, Callable[[Path], object]]]) -> None:
        """Write every ``(path, write)`` of one run, all or none.

        Each ``write(temporary)`` fills a temporary file beside its target (flushed to disk);
        only when every one is written are they renamed onto their targets, one after the
        other with SIGINT and SIGTERM held back, so that an interruption or a failed write
        (a full disk) leaves every previous file as it was and no temporary behind. A
        signal held back is delivered after the renames. Raises :class:`OutputError`."""
        from qverify.signals import SignalsHeld

        staged: list[tuple[str, Path, Path, bool, int]] = []
        try:
            for path, write in writes:
                name = str(path)
                try:
                    target = Path(os.path.realpath(name))
                    existed = target.exists()
                    mode = stat.S_IMODE(target.stat().st_mode) if existed else 0o666 & ~_umask()
                    target.parent.mkdir(parents=True, exist_ok=True)
                    handle, temporary = tempfile.mkstemp(
                        prefix=".qverify-", suffix=".tmp", dir=target.parent
                    )
                    os.close(handle)
                except OSError as exc:
                    raise OutputError(f"cannot write {name!r}: {exc.strerror or exc}") from None
                staged.append((name, target, Path(temporary), existed, mode))
                try:
                    write(Path(temporary))
                    with open(temporary, "rb+") as stream:
                        os.fsync(stream.fileno())
                    os.chmod(temporary, mode)
                except OSError as exc:
                    kept = " (the existing file is unchanged)" if existed else ""
                    others = "; no output of this run was written" if len(writes) > 1 else ""
                    raise OutputError(
                        f"cannot write {name!r}: {exc.strerror or exc}{kept}{others}"
                    ) from None
            if self.checkpoint is not None:
                self.checkpoint()
            # SIGINT and SIGTERM wait for the renames (qverify.signals: blocking them in this
            # thread would not stop another thread from taking them).
            with SignalsHeld():
                replaced = []
                try:
                    for name, target, temporary, existed, _ in staged:
                        os.replace(temporary, target)
                        replaced.append((name, existed))
                except OSError as exc:
                    raise OutputError(f"cannot write {name!r}: {exc.strerror or exc}") from None
        finally:
            for _, _, temporary, _, _ in staged:
                if os.path.exists(temporary):
                    os.unlink(temporary)
        for name, existed in replaced:
            self._announce(name, existed)

    def write_texts(self, texts: list[tuple[str | Path, str]]) -> None:
        """:meth:`write_all` for texts (UTF-8, see :func:`atomic_write_text`)."""

        def writer(text: str) -> Callable[[Path], object]:
            data = text.encode("utf-8", errors="backslashreplace")
            return lambda temporary: temporary.write_bytes(data)

        self.write_all([(path, writer(text)) for path, text in texts])

    def write_with(self, path: str | Path, write: Callable[[Path], object]) -> None:
        if self.checkpoint is not None:
            self.checkpoint()
        self._announce(path, atomic_write(path, write))
