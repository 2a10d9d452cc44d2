//! Endpoints: connection strings as MAVProxy and rust-mavlink spell them, and
//! the sockets behind them.
//!
//! `udpin:HOST:PORT` binds one socket that many vehicles send to; every
//! datagram's source address is kept as its [`Peer`] so that replies go to
//! each vehicle's own address (the hub routes by system id). `udpout:` sends
//! to one address; `tcpout:` connects; `tcpin:` accepts any number of
//! clients; `serial:DEVICE:BAUD` opens a character device and sets it to raw
//! 8N1 at BAUD with termios.
//!
//! Depends on tokio (net, fs, io) and libc (termios) only; the hub drives these.

use std::net::SocketAddr;
use std::sync::Arc;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::sync::{Mutex, mpsc};

use crate::exit::{self, Coded};

/// A bad connection string or an endpoint that cannot be opened.
#[derive(Debug, thiserror::Error)]
pub enum EndpointError {
    #[error(
        "connection string {0:?} has no known scheme: use udpin:, udpout:, tcpin:, tcpout: or serial:"
    )]
    Scheme(String),
    #[error("connection string {text:?}: {detail}")]
    Syntax { text: String, detail: String },
    #[error("cannot open {text}: {source}")]
    Open {
        text: String,
        source: std::io::Error,
    },
}

impl Coded for EndpointError {
    fn exit_code(&self) -> u8 {
        match self {
            Self::Open { .. } => exit::LINK,
            _ => exit::BAD_INPUT,
        }
    }
}

/// A parsed connection string.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum EndpointSpec {
    UdpIn { host: String, port: u16 },
    UdpOut { host: String, port: u16 },
    TcpIn { host: String, port: u16 },
    TcpOut { host: String, port: u16 },
    Serial { device: String, baud: u32 },
}

fn host_port(text: &str, rest: &str) -> Result<(String, u16), EndpointError> {
    let syntax = |detail: &str| EndpointError::Syntax {
        text: text.into(),
        detail: detail.into(),
    };
    let (host, port) = rest
        .rsplit_once(':')
        .ok_or_else(|| syntax("expected HOST:PORT"))?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.is_empty() {
        return Err(syntax("empty host"));
    }
    // All digits and dots is an IPv4 address, never a host name to look up.
    if host.chars().all(|c| c.is_ascii_digit() || c == '.')
        && host.parse::<std::net::Ipv4Addr>().is_err()
    {
        return Err(syntax(&format!("{host} is not an IPv4 address")));
    }
    let port = port
        .parse::<u16>()
        .map_err(|_| syntax("port must be an integer in 0..=65535"))?;
    Ok((host.to_string(), port))
}

/// The baud rates a serial endpoint can be set to (as `serial::speed`).
pub const BAUDS: [u32; 12] = [
    9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 921600, 1000000, 1500000, 2000000,
];

impl EndpointSpec {
    pub fn parse(text: &str) -> Result<Self, EndpointError> {
        let (scheme, rest) = text
            .split_once(':')
            .ok_or_else(|| EndpointError::Scheme(text.into()))?;
        Ok(match scheme {
            "udpin" => {
                let (host, port) = host_port(text, rest)?;
                Self::UdpIn { host, port }
            }
            "udpout" => {
                let (host, port) = host_port(text, rest)?;
                Self::UdpOut { host, port }
            }
            "tcpin" => {
                let (host, port) = host_port(text, rest)?;
                Self::TcpIn { host, port }
            }
            "tcpout" => {
                let (host, port) = host_port(text, rest)?;
                Self::TcpOut { host, port }
            }
            "serial" => {
                let (device, baud) =
                    rest.rsplit_once(':').ok_or_else(|| EndpointError::Syntax {
                        text: text.into(),
                        detail: "expected serial:DEVICE:BAUD".into(),
                    })?;
                let baud = baud
                    .parse::<u32>()
                    .ok()
                    .filter(|b| BAUDS.contains(b))
                    .ok_or_else(|| EndpointError::Syntax {
                        text: text.into(),
                        detail: format!(
                            "baud {baud:?} is not a standard rate ({})",
                            BAUDS.map(|b| b.to_string()).join(", ")
                        ),
                    })?;
                if device.is_empty() {
                    return Err(EndpointError::Syntax {
                        text: text.into(),
                        detail: "empty device".into(),
                    });
                }
                Self::Serial {
                    device: device.into(),
                    baud,
                }
            }
            _ => return Err(EndpointError::Scheme(text.into())),
        })
    }
}

impl std::fmt::Display for EndpointSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::UdpIn { host, port } => write!(f, "udpin:{host}:{port}"),
            Self::UdpOut { host, port } => write!(f, "udpout:{host}:{port}"),
            Self::TcpIn { host, port } => write!(f, "tcpin:{host}:{port}"),
            Self::TcpOut { host, port } => write!(f, "tcpout:{host}:{port}"),
            Self::Serial { device, baud } => write!(f, "serial:{device}:{baud}"),
        }
    }
}

/// Who sent a chunk of bytes on an endpoint, and where replies go.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Peer {
    /// A UDP source address.
    Udp(SocketAddr),
    /// A stream connection (TCP client number or the serial line).
    Stream(u32),
}

/// Bytes received on an endpoint.
pub struct Chunk {
    pub endpoint: usize,
    pub peer: Peer,
    /// A whole datagram (frames never span datagrams) or a stream piece.
    pub datagram: bool,
    pub bytes: Vec<u8>,
}

/// Where an endpoint's readers put what they receive. Each reader task
/// owns a clone (one per TCP client), so a sink may keep per-reader state
/// such as a frame splitter and handle the bytes on the reader's own task
/// (the hub does: no hand-off to another task per frame).
pub trait ChunkSink: Clone + Send + 'static {
    /// Takes one chunk; false stops the reader (the receiver is gone).
    fn deliver(&mut self, chunk: Chunk) -> impl std::future::Future<Output = bool> + Send;
}

/// A channel to one receiving task (the forwarder's and the replay's).
impl ChunkSink for mpsc::Sender<Chunk> {
    async fn deliver(&mut self, chunk: Chunk) -> bool {
        self.send(chunk).await.is_ok()
    }
}

type StreamWriter = Box<dyn tokio::io::AsyncWrite + Send + Unpin>;

/// The sending side of an open endpoint.
pub enum Sender {
    Udp {
        socket: Arc<UdpSocket>,
        /// Fixed destination for `udpout`.
        fixed: Option<SocketAddr>,
    },
    Streams(Arc<Mutex<Vec<(u32, StreamWriter)>>>),
}

/// An open endpoint: its sender and the address it is bound to.
pub struct Opened {
    pub spec: EndpointSpec,
    pub sender: Sender,
    /// Local address for UDP/TCP-in endpoints (port 0 binds resolve here).
    pub local_addr: Option<SocketAddr>,
}

impl Sender {
    /// Sends one frame to `peer`, or to every known peer when `None`.
    /// `known_udp` lists the UDP peers learned on this endpoint.
    pub async fn send(&self, peer: Option<Peer>, known_udp: &[SocketAddr], bytes: &[u8]) {
        // Send errors are not fatal: a vehicle that went away shows up as
        // stale in the fleet and as timeouts in the protocols.
        match self {
            Self::Udp { socket, fixed } => match (peer, fixed) {
                (Some(Peer::Udp(addr)), _) => {
                    let _ = socket.send_to(bytes, addr).await;
                }
                (_, Some(addr)) => {
                    let _ = socket.send_to(bytes, addr).await;
                }
                (_, None) => {
                    for addr in known_udp {
                        let _ = socket.send_to(bytes, addr).await;
                    }
                }
            },
            Self::Streams(writers) => {
                let mut ws = writers.lock().await;
                let mut dead = Vec::new();
                for (id, w) in ws.iter_mut() {
                    if (peer.is_none() || peer == Some(Peer::Stream(*id)))
                        && w.write_all(bytes).await.is_err()
                    {
                        dead.push(*id);
                    }
                }
                ws.retain(|(id, _)| !dead.contains(id));
            }
        }
    }
}

async fn resolve(text: &str, host: &str, port: u16) -> Result<SocketAddr, EndpointError> {
    tokio::net::lookup_host((host, port))
        .await
        .map_err(|source| EndpointError::Open {
            text: text.into(),
            source,
        })?
        .next()
        .ok_or_else(|| EndpointError::Open {
            text: text.into(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "host has no address"),
        })
}

fn spawn_stream_reader<R, S>(index: usize, id: u32, mut r: R, mut tx: S)
where
    R: tokio::io::AsyncRead + Send + Unpin + 'static,
    S: ChunkSink,
{
    tokio::spawn(async move {
        let mut buf = vec![0u8; 4096];
        loop {
            match r.read(&mut buf).await {
                Ok(0) | Err(_) => break,
                Ok(n) => {
                    let chunk = Chunk {
                        endpoint: index,
                        peer: Peer::Stream(id),
                        datagram: false,
                        bytes: buf[..n].to_vec(),
                    };
                    if !tx.deliver(chunk).await {
                        break;
                    }
                }
            }
        }
    });
}

/// Opens an endpoint and starts its reader task, which hands received
/// bytes to `tx` tagged with `index`.
pub async fn open<S: ChunkSink>(
    spec: EndpointSpec,
    index: usize,
    tx: S,
) -> Result<Opened, EndpointError> {
    let text = spec.to_string();
    let open_err = |source| EndpointError::Open {
        text: text.clone(),
        source,
    };
    match &spec {
        EndpointSpec::UdpIn { host, port } | EndpointSpec::UdpOut { host, port } => {
            let is_in = matches!(spec, EndpointSpec::UdpIn { .. });
            let addr = resolve(&text, host, *port).await?;
            let (bind, fixed) = if is_in {
                (addr, None)
            } else {
                let any: SocketAddr = if addr.is_ipv4() {
                    if addr.ip().is_loopback() {
                        "127.0.0.1:0"
                    } else {
                        "0.0.0.0:0"
                    }
                } else {
                    "[::]:0"
                }
                .parse()
                .expect("literal address");
                (any, Some(addr))
            };
            let socket = UdpSocket::bind(bind).await.map_err(open_err)?;
            enlarge_receive_buffer(&socket);
            let socket = Arc::new(socket);
            let local_addr = socket.local_addr().ok();
            let rx_socket = socket.clone();
            let mut tx = tx;
            tokio::spawn(async move {
                let mut buf = vec![0u8; 65_536];
                loop {
                    match rx_socket.recv_from(&mut buf).await {
                        Ok((n, from)) => {
                            let chunk = Chunk {
                                endpoint: index,
                                peer: Peer::Udp(from),
                                datagram: true,
                                bytes: buf[..n].to_vec(),
                            };
                            if !tx.deliver(chunk).await {
                                break;
                            }
                        }
                        // ICMP "port unreachable" surfaces as an error on
                        // some systems: keep listening.
                        Err(_) => tokio::time::sleep(std::time::Duration::from_millis(5)).await,
                    }
                }
            });
            Ok(Opened {
                spec,
                sender: Sender::Udp { socket, fixed },
                local_addr,
            })
        }
        EndpointSpec::TcpOut { host, port } => {
            let addr = resolve(&text, host, *port).await?;
            let stream = TcpStream::connect(addr).await.map_err(open_err)?;
            let _ = stream.set_nodelay(true);
            let (r, w) = stream.into_split();
            spawn_stream_reader(index, 0, r, tx);
            let writers: Vec<(u32, StreamWriter)> = vec![(0, Box::new(w))];
            Ok(Opened {
                spec,
                sender: Sender::Streams(Arc::new(Mutex::new(writers))),
                local_addr: None,
            })
        }
        EndpointSpec::TcpIn { host, port } => {
            let addr = resolve(&text, host, *port).await?;
            let listener = TcpListener::bind(addr).await.map_err(open_err)?;
            let local_addr = listener.local_addr().ok();
            let writers: Arc<Mutex<Vec<(u32, StreamWriter)>>> = Arc::default();
            let ws = writers.clone();
            tokio::spawn(async move {
                let mut next_id = 0u32;
                while let Ok((stream, _)) = listener.accept().await {
                    let _ = stream.set_nodelay(true);
                    let (r, w) = stream.into_split();
                    ws.lock().await.push((next_id, Box::new(w)));
                    spawn_stream_reader(index, next_id, r, tx.clone());
                    next_id += 1;
                }
            });
            Ok(Opened {
                spec,
                sender: Sender::Streams(writers),
                local_addr,
            })
        }
        EndpointSpec::Serial { device, baud } => {
            let std_file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .open(device)
                .map_err(open_err)?;
            serial::configure(&std_file, *baud).map_err(open_err)?;
            let file = tokio::fs::File::from_std(std_file);
            let reader = file.try_clone().await.map_err(open_err)?;
            spawn_stream_reader(index, 0, reader, tx);
            let writers: Vec<(u32, StreamWriter)> = vec![(0, Box::new(file))];
            Ok(Opened {
                spec,
                sender: Sender::Streams(Arc::new(Mutex::new(writers))),
                local_addr: None,
            })
        }
    }
}

/// Puts a serial line into raw 8N1 mode at a standard baud rate (termios).
mod serial {
    use std::os::fd::AsRawFd;

    /// The termios speed constant for `baud`, for the rates autopilots use.
    fn speed(baud: u32) -> Option<libc::speed_t> {
        Some(match baud {
            9600 => libc::B9600,
            19200 => libc::B19200,
            38400 => libc::B38400,
            57600 => libc::B57600,
            115200 => libc::B115200,
            230400 => libc::B230400,
            460800 => libc::B460800,
            500000 => libc::B500000,
            921600 => libc::B921600,
            1000000 => libc::B1000000,
            1500000 => libc::B1500000,
            2000000 => libc::B2000000,
            _ => return None,
        })
    }

    pub fn configure(file: &std::fs::File, baud: u32) -> std::io::Result<()> {
        let Some(speed) = speed(baud) else {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("unsupported baud rate {baud} (use 57600, 115200, 921600, ...)"),
            ));
        };
        let fd = file.as_raw_fd();
        // SAFETY: `fd` is an open descriptor owned by `file` for the whole
        // call, and `tio` is a plain C struct filled in by tcgetattr.
        unsafe {
            let mut tio: libc::termios = std::mem::zeroed();
            if libc::tcgetattr(fd, &mut tio) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            libc::cfmakeraw(&mut tio);
            // No modem control, receiver on: USB and UART adapters alike.
            tio.c_cflag |= libc::CLOCAL | libc::CREAD;
            if libc::cfsetispeed(&mut tio, speed) != 0
                || libc::cfsetospeed(&mut tio, speed) != 0
                || libc::tcsetattr(fd, libc::TCSANOW, &tio) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
        }
        Ok(())
    }

    /// The input speed a descriptor is set to (tests).
    #[cfg(test)]
    pub fn current_speed(fd: i32) -> libc::speed_t {
        // SAFETY: as above; the caller keeps `fd` open.
        unsafe {
            let mut tio: libc::termios = std::mem::zeroed();
            assert_eq!(libc::tcgetattr(fd, &mut tio), 0);
            libc::cfgetispeed(&tio)
        }
    }

    #[cfg(test)]
    pub fn speed_of(baud: u32) -> Option<libc::speed_t> {
        speed(baud)
    }
}

/// The receive buffer asked for on UDP endpoints.
const UDP_RECEIVE_BUFFER_BYTES: i32 = 4 << 20;

/// One `udpin` socket carries a whole fleet: 100 vehicles send ~3,500
/// datagrams a second, and Linux's default receive buffer (208 KiB, counted
/// in kernel bookkeeping of ~1 KiB per small datagram) holds well under a
/// tenth of a second of that, so a moment of CPU contention drops telemetry
/// and mission replies (seen in the bridge bench as `RcvbufErrors` and
/// re-sent mission items). Ask for 4 MiB; the kernel caps the request at
/// `net.core.rmem_max`, and a refusal only leaves the default in place.
fn enlarge_receive_buffer(socket: &UdpSocket) {
    #[cfg(unix)]
    {
        use std::os::fd::AsRawFd;
        let bytes: libc::c_int = UDP_RECEIVE_BUFFER_BYTES;
        // SAFETY: a valid open descriptor and a c_int option value of the
        // size passed.
        let rc = unsafe {
            libc::setsockopt(
                socket.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_RCVBUF,
                (&bytes as *const libc::c_int).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
        if rc != 0 {
            tracing::warn!(
                "could not enlarge the UDP receive buffer: {}",
                std::io::Error::last_os_error()
            );
        }
    }
    #[cfg(not(unix))]
    let _ = socket;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The size the kernel reports for a socket's receive buffer.
    fn receive_buffer_bytes(socket: &UdpSocket) -> i64 {
        use std::os::fd::AsRawFd;
        let mut bytes: libc::c_int = 0;
        let mut len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
        // SAFETY: valid descriptor; out-pointers to a c_int and its length.
        let rc = unsafe {
            libc::getsockopt(
                socket.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_RCVBUF,
                (&mut bytes as *mut libc::c_int).cast(),
                &mut len,
            )
        };
        assert_eq!(rc, 0);
        i64::from(bytes)
    }

    /// A fleet-wide udpin socket (and a udpout one) gets the large buffer
    /// from `open`, up to the kernel's cap (Linux reports twice the granted
    /// size); a plain socket keeps the default.
    #[tokio::test]
    async fn udp_endpoints_get_a_fleet_sized_receive_buffer() {
        let plain = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let default = receive_buffer_bytes(&plain);
        let cap = std::fs::read_to_string("/proc/sys/net/core/rmem_max")
            .ok()
            .and_then(|s| s.trim().parse::<i64>().ok())
            .unwrap_or(i64::from(UDP_RECEIVE_BUFFER_BYTES));
        let want = cap.min(i64::from(UDP_RECEIVE_BUFFER_BYTES));
        for text in ["udpin:127.0.0.1:0", "udpout:127.0.0.1:9"] {
            let (tx, _rx) = mpsc::channel(1);
            let opened = open(EndpointSpec::parse(text).unwrap(), 0, tx)
                .await
                .unwrap();
            let Sender::Udp { socket, .. } = &opened.sender else {
                panic!("{text}: not a UDP sender");
            };
            let got = receive_buffer_bytes(socket);
            assert!(
                got >= want,
                "{text}: receive buffer {got} B, want >= {want} B (default {default} B)"
            );
        }
    }

    /// A pseudo-terminal stands in for a UART: the endpoint must put the
    /// line into raw mode at the requested baud rate and carry bytes both ways.
    #[tokio::test]
    async fn serial_sets_the_baud_rate_and_carries_bytes() {
        use std::io::{Read, Write};
        use std::os::fd::FromRawFd;
        let (mut master_fd, mut slave_fd) = (0, 0);
        // SAFETY: openpty writes two new descriptors into the out-pointers.
        let rc = unsafe {
            libc::openpty(
                &mut master_fd,
                &mut slave_fd,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(rc, 0, "openpty failed");
        let slave_path = std::fs::read_link(format!("/proc/self/fd/{slave_fd}")).unwrap();
        // SAFETY: the descriptors are fresh and owned from here on.
        let mut master = unsafe { std::fs::File::from_raw_fd(master_fd) };
        let slave_keepalive = unsafe { std::fs::File::from_raw_fd(slave_fd) };
        assert_ne!(
            serial::current_speed(slave_fd),
            serial::speed_of(57600).unwrap(),
            "the test needs a line that is not at 57600 yet"
        );

        let spec = EndpointSpec::parse(&format!("serial:{}:57600", slave_path.display())).unwrap();
        let (tx, mut rx) = mpsc::channel(8);
        let opened = open(spec, 3, tx).await.unwrap();
        assert_eq!(
            serial::current_speed(slave_fd),
            serial::speed_of(57600).unwrap()
        );

        // Raw mode: bytes a terminal would cook (0x0d, 0x03) pass unchanged.
        let frame = [0xfd, 0x0d, 0x03, 0x00, 0x7f];
        master.write_all(&frame).unwrap();
        let mut got = Vec::new();
        while got.len() < frame.len() {
            let chunk = tokio::time::timeout(std::time::Duration::from_secs(5), rx.recv())
                .await
                .expect("no bytes from the serial line")
                .unwrap();
            assert_eq!((chunk.endpoint, chunk.peer), (3, Peer::Stream(0)));
            got.extend(chunk.bytes);
        }
        assert_eq!(got, frame);

        opened.sender.send(None, &[], &[0xfe, 0x0a]).await;
        let mut back = [0u8; 2];
        master.read_exact(&mut back).unwrap();
        assert_eq!(back, [0xfe, 0x0a]);
        drop(slave_keepalive);
    }

    /// A nonstandard baud rate is bad input when parsed (exit 2), not a
    /// failed open after the fact (exit 5).
    #[test]
    fn serial_rejects_a_nonstandard_baud_rate() {
        let err = EndpointSpec::parse("serial:/dev/null:12345").unwrap_err();
        assert_eq!(err.exit_code(), exit::BAD_INPUT);
        assert!(err.to_string().contains("serial:/dev/null:12345"), "{err}");
    }

    #[test]
    fn parses_every_scheme() {
        assert_eq!(
            EndpointSpec::parse("udpin:0.0.0.0:14550").unwrap(),
            EndpointSpec::UdpIn {
                host: "0.0.0.0".into(),
                port: 14550
            }
        );
        assert_eq!(
            EndpointSpec::parse("udpout:127.0.0.1:14555")
                .unwrap()
                .to_string(),
            "udpout:127.0.0.1:14555"
        );
        assert!(matches!(
            EndpointSpec::parse("tcpout:localhost:5760").unwrap(),
            EndpointSpec::TcpOut { port: 5760, .. }
        ));
        assert!(matches!(
            EndpointSpec::parse("tcpin:[::1]:5760").unwrap(),
            EndpointSpec::TcpIn { ref host, port: 5760 } if host == "::1"
        ));
        assert_eq!(
            EndpointSpec::parse("serial:/dev/ttyACM0:57600").unwrap(),
            EndpointSpec::Serial {
                device: "/dev/ttyACM0".into(),
                baud: 57600
            }
        );
    }

    #[test]
    fn bad_strings_say_what_is_wrong() {
        let e = |s: &str| EndpointSpec::parse(s).unwrap_err().to_string();
        assert!(e("udp:1.2.3.4:5").contains("no known scheme"));
        assert!(e("14550").contains("no known scheme"));
        assert!(e("udpin:0.0.0.0").contains("HOST:PORT"));
        assert!(e("udpin:0.0.0.0:99999").contains("port"));
        assert!(e("serial:/dev/ttyUSB0:fast").contains("baud"));
        assert!(e("tcpout::5760").contains("empty host"));
        // Bad input at parse time (exit 2), not a failed open (exit 5).
        assert!(e("udpout:256.1.1.1:5").contains("256.1.1.1 is not an IPv4 address"));
        assert!(e("serial:/dev/ttyUSB0:12345").contains("not a standard rate"));
        assert!(EndpointSpec::parse("udpout:10.0.0.1:5").is_ok());
        for b in BAUDS {
            assert!(serial::speed_of(b).is_some(), "{b}");
        }
    }
}
