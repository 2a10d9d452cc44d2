//! A vehicle's UDP socket and its batched sends: the datagrams one vehicle
//! sends at one instant go to the kernel in one `sendmmsg` call on Linux,
//! still one datagram per MAVLink frame as ArduPilot sends them (its SITL
//! UDP driver writes on MAVLink frame boundaries; the reference binary,
//! measured, puts exactly one frame in every datagram). Elsewhere one
//! `send_to` per datagram.
//!
//! Why: with 255 vehicles streaming, the per-datagram `sendto` (kernel entry
//! and, on one core, a switch to the woken receiver after every datagram)
//! was most of the time; one call per batch pays both once.
//!
//! On Unix the socket is registered with tokio's reactor for reading only.
//! A socket registered for writing too (as `tokio::net::UdpSocket` is) gets
//! a writable edge each time the kernel frees a sent datagram, which wakes
//! the reactor thread parked in `epoll_wait`: one thread switch per send
//! call, which at 255 streaming vehicles cost more than the sends. Sends
//! never wait for room (a full buffer loses the datagram, as UDP may), so
//! nothing needs the writable edge.

use std::net::SocketAddr;

/// A bound non-blocking UDP socket: awaitable receive, batched send.
#[derive(Debug)]
pub struct VehicleSocket {
    #[cfg(unix)]
    inner: tokio::io::unix::AsyncFd<std::net::UdpSocket>,
    #[cfg(not(unix))]
    inner: tokio::net::UdpSocket,
}

impl VehicleSocket {
    /// Binds `addr`; must be called inside a tokio runtime.
    pub fn bind(addr: SocketAddr) -> std::io::Result<Self> {
        let s = std::net::UdpSocket::bind(addr)?;
        s.set_nonblocking(true)?;
        #[cfg(unix)]
        // SAFETY: the std socket owns its descriptor, open and unchanged
        // until the AsyncFd (which owns the socket) is dropped.
        let inner = unsafe {
            tokio::io::unix::AsyncFd::register_with_interest(s, tokio::io::Interest::READABLE)
        }?;
        #[cfg(not(unix))]
        let inner = tokio::net::UdpSocket::from_std(s)?;
        Ok(VehicleSocket { inner })
    }

    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        #[cfg(unix)]
        {
            self.std().local_addr()
        }
        #[cfg(not(unix))]
        {
            self.inner.local_addr()
        }
    }

    #[cfg(unix)]
    fn std(&self) -> &std::net::UdpSocket {
        self.inner.get_ref()
    }

    /// Waits for the next datagram: (length, source).
    pub async fn recv_from(&self, buf: &mut [u8]) -> std::io::Result<(usize, SocketAddr)> {
        #[cfg(unix)]
        {
            loop {
                let mut ready = self.inner.readable().await?;
                match ready.try_io(|s| s.get_ref().recv_from(buf)) {
                    Ok(r) => return r,
                    // Drained: the readiness was cleared, wait for the next edge.
                    Err(_would_block) => continue,
                }
            }
        }
        #[cfg(not(unix))]
        {
            self.inner.recv_from(buf).await
        }
    }

    /// Sends each `(to, bytes)` as its own datagram, in order, without
    /// waiting. A datagram the kernel refuses (a full buffer, an
    /// unreachable peer) is lost, as any UDP datagram may be, and the rest
    /// still go. Returns how many were sent.
    pub fn send_batch(&self, batch: &[(SocketAddr, &[u8])]) -> usize {
        #[cfg(target_os = "linux")]
        {
            linux::send_batch(self.std(), batch)
        }
        #[cfg(all(unix, not(target_os = "linux")))]
        {
            batch
                .iter()
                .filter(|(to, bytes)| self.std().send_to(bytes, *to).is_ok())
                .count()
        }
        #[cfg(not(unix))]
        {
            batch
                .iter()
                .filter(|(to, bytes)| self.inner.try_send_to(bytes, *to).is_ok())
                .count()
        }
    }
}

#[cfg(target_os = "linux")]
mod linux {
    use std::net::SocketAddr;
    use std::os::fd::AsRawFd;

    /// Datagrams per `sendmmsg` call (the stack arrays' size); a vehicle
    /// sends a handful per physics step.
    const CHUNK: usize = 32;

    /// `to` as a C socket address in `out`; returns its length.
    fn sockaddr(to: &SocketAddr, out: &mut libc::sockaddr_storage) -> libc::socklen_t {
        // SAFETY: sockaddr_storage is large and aligned enough for either
        // address type, and every field written is plain data.
        unsafe {
            match to {
                SocketAddr::V4(a) => {
                    let sin = &mut *(out as *mut libc::sockaddr_storage as *mut libc::sockaddr_in);
                    sin.sin_family = libc::AF_INET as libc::sa_family_t;
                    sin.sin_port = a.port().to_be();
                    sin.sin_addr = libc::in_addr {
                        s_addr: u32::from_ne_bytes(a.ip().octets()),
                    };
                    std::mem::size_of::<libc::sockaddr_in>() as libc::socklen_t
                }
                SocketAddr::V6(a) => {
                    let sin6 =
                        &mut *(out as *mut libc::sockaddr_storage as *mut libc::sockaddr_in6);
                    sin6.sin6_family = libc::AF_INET6 as libc::sa_family_t;
                    sin6.sin6_port = a.port().to_be();
                    sin6.sin6_flowinfo = a.flowinfo();
                    sin6.sin6_addr = libc::in6_addr {
                        s6_addr: a.ip().octets(),
                    };
                    sin6.sin6_scope_id = a.scope_id();
                    std::mem::size_of::<libc::sockaddr_in6>() as libc::socklen_t
                }
            }
        }
    }

    pub(super) fn send_batch(socket: &std::net::UdpSocket, batch: &[(SocketAddr, &[u8])]) -> usize {
        let fd = socket.as_raw_fd();
        let mut sent = 0;
        for chunk in batch.chunks(CHUNK) {
            // SAFETY: all-zero is a valid value of these C structs.
            let mut addrs: [libc::sockaddr_storage; CHUNK] = unsafe { std::mem::zeroed() };
            let mut iovs: [libc::iovec; CHUNK] = unsafe { std::mem::zeroed() };
            let mut msgs: [libc::mmsghdr; CHUNK] = unsafe { std::mem::zeroed() };
            for (i, (to, bytes)) in chunk.iter().enumerate() {
                let len = sockaddr(to, &mut addrs[i]);
                // The kernel only reads through iov_base (a send).
                iovs[i].iov_base = bytes.as_ptr() as *mut libc::c_void;
                iovs[i].iov_len = bytes.len();
                let h = &mut msgs[i].msg_hdr;
                h.msg_name = &mut addrs[i] as *mut libc::sockaddr_storage as *mut libc::c_void;
                h.msg_namelen = len;
                h.msg_iov = &mut iovs[i];
                h.msg_iovlen = 1;
            }
            let mut next = 0;
            while next < chunk.len() {
                // SAFETY: msgs[next..chunk.len()] point into addrs / iovs /
                // batch, all alive and unmoved for the call; MSG_DONTWAIT
                // keeps it from blocking (the socket is non-blocking anyway).
                let r = unsafe {
                    libc::sendmmsg(
                        fd,
                        msgs.as_mut_ptr().add(next),
                        (chunk.len() - next) as libc::c_uint,
                        libc::MSG_DONTWAIT,
                    )
                };
                if r > 0 {
                    sent += r as usize;
                    next += r as usize;
                } else {
                    // The datagram at `next` was refused: lost, go on.
                    next += 1;
                }
            }
        }
        sent
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every datagram arrives whole and in order, to each of two peers, an
    /// IPv4 and (where the host has it) an IPv6 one, across more than one
    /// `sendmmsg` chunk.
    #[tokio::test]
    async fn a_batch_arrives_as_separate_datagrams_in_order() {
        let tx = VehicleSocket::bind("127.0.0.1:0".parse().unwrap()).unwrap();
        let a = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let b = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        for s in [&a, &b] {
            s.set_read_timeout(Some(std::time::Duration::from_secs(2)))
                .unwrap();
        }
        let payloads: Vec<Vec<u8>> = (0..75u8).map(|k| vec![k; 1 + k as usize]).collect();
        let batch: Vec<(SocketAddr, &[u8])> = payloads
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let to = if k % 3 == 0 { &b } else { &a };
                (to.local_addr().unwrap(), p.as_slice())
            })
            .collect();
        assert_eq!(tx.send_batch(&batch), 75);
        let mut buf = [0u8; 256];
        for (k, p) in payloads.iter().enumerate() {
            let s = if k % 3 == 0 { &b } else { &a };
            let (n, from) = s.recv_from(&mut buf).unwrap();
            assert_eq!(&buf[..n], p.as_slice(), "datagram {k}");
            assert_eq!(from, tx.local_addr().unwrap());
        }
        // An unreachable destination loses its datagram, not the others.
        let dead = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let gone = dead.local_addr().unwrap();
        drop(dead);
        let to_a = a.local_addr().unwrap();
        let n = tx.send_batch(&[(gone, b"x"), (to_a, b"after")]);
        assert!(n >= 1);
        let (n, _) = a.recv_from(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"after");
        if let Ok(v6) = std::net::UdpSocket::bind("[::1]:0") {
            let tx6 = VehicleSocket::bind("[::1]:0".parse().unwrap()).unwrap();
            v6.set_read_timeout(Some(std::time::Duration::from_secs(2)))
                .unwrap();
            assert_eq!(tx6.send_batch(&[(v6.local_addr().unwrap(), b"six")]), 1);
            let (n, _) = v6.recv_from(&mut buf).unwrap();
            assert_eq!(&buf[..n], b"six");
        }
    }
}
