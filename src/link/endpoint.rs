//! Endpoints: connection strings as MAVProxy and rust-mavlink spell them, and
//! the sockets behind them.
//!
//! `udpin:HOST:PORT` binds one socket that many vehicles send to; every
//! datagram's source address is kept as its [`Peer`] so that replies go to
//! each vehicle's own address (the hub routes by system id). `udpout:` sends
//! to one address; `tcpout:` connects; `tcpin:` accepts any number of
//! clients; `serial:DEVICE:BAUD` opens a character device.
//!
//! Depends on tokio (net, fs, io) only; the hub drives these.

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
    let port = port
        .parse::<u16>()
        .map_err(|_| syntax("port must be an integer in 0..=65535"))?;
    Ok((host.to_string(), port))
}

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
                let baud = baud.parse::<u32>().ok().filter(|b| *b > 0).ok_or_else(|| {
                    EndpointError::Syntax {
                        text: text.into(),
                        detail: format!("baud {baud:?} must be a positive integer"),
                    }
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

fn spawn_stream_reader<R>(index: usize, id: u32, mut r: R, tx: mpsc::Sender<Chunk>)
where
    R: tokio::io::AsyncRead + Send + Unpin + 'static,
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
                    if tx.send(chunk).await.is_err() {
                        break;
                    }
                }
            }
        }
    });
}

/// Opens an endpoint and starts its reader task, which forwards received
/// bytes to `tx` tagged with `index`.
pub async fn open(
    spec: EndpointSpec,
    index: usize,
    tx: mpsc::Sender<Chunk>,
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
            let socket = Arc::new(UdpSocket::bind(bind).await.map_err(open_err)?);
            let local_addr = socket.local_addr().ok();
            let rx_socket = socket.clone();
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
                            if tx.send(chunk).await.is_err() {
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
        EndpointSpec::Serial { device, .. } => {
            // The baud rate is not set here (that needs termios, which no
            // dependency of mavdock offers): USB CDC autopilot ports ignore
            // it; for UART adapters set it beforehand (`stty -F DEV BAUD raw`).
            let file = tokio::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .open(device)
                .await
                .map_err(open_err)?;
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

#[cfg(test)]
mod tests {
    use super::*;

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
    }
}
