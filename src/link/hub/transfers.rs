//! The hub's transfers: uploads, downloads, commands and parameter reads,
//! each one of the link's I/O-free state machines driven to completion by
//! [`Hub::drive`] on the receive path.

use super::*;

/// Upload options.
#[derive(Debug, Clone, Copy)]
pub struct UploadOptions {
    /// Read the mission back and compare item by item.
    pub verify: bool,
    pub mission_type: MavMissionType,
    /// Seconds to wait for the vehicle's first HEARTBEAT (needed to know
    /// its autopilot and address).
    pub wait_vehicle_s: f64,
}

impl Default for UploadOptions {
    fn default() -> Self {
        Self {
            verify: false,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            wait_vehicle_s: 10.0,
        }
    }
}

/// Uploads running concurrently to many vehicles, each with its own
/// progress channel (for one progress bar per vehicle).
pub struct FleetUpload {
    /// Per system id: items handed over so far.
    pub progress: std::collections::BTreeMap<u8, watch::Receiver<Progress>>,
    tasks: tokio::task::JoinSet<(u8, Result<UploadReport, MissionError>)>,
}

impl FleetUpload {
    /// Waits for every upload; results sorted by system id.
    pub async fn finish(mut self) -> Vec<(u8, Result<UploadReport, MissionError>)> {
        let mut out = Vec::new();
        while let Some(r) = self.tasks.join_next().await {
            match r {
                Ok(v) => out.push(v),
                // A panicked upload task is a bug; surface it as such.
                Err(e) => std::panic::resume_unwind(e.into_panic()),
            }
        }
        out.sort_by_key(|(id, _)| *id);
        out
    }
}

/// The common shape of the protocol state machines, for one driver loop.
trait Machine {
    fn on_message(&mut self, header: &MavHeader, msg: &Msg, now: Duration) -> Vec<Msg>;
    fn on_tick(&mut self, now: Duration) -> Vec<Msg>;
    fn deadline(&self) -> Option<Duration>;
    fn finished(&self) -> bool;
    fn progress(&self) -> Progress;
}

/// The machines share these inherent methods; this forwards them to the trait.
macro_rules! impl_machine {
    ($t:ty, $progress:expr) => {
        impl Machine for $t {
            fn on_message(&mut self, h: &MavHeader, m: &Msg, now: Duration) -> Vec<Msg> {
                <$t>::on_message(self, h, m, now)
            }
            fn on_tick(&mut self, now: Duration) -> Vec<Msg> {
                <$t>::on_tick(self, now)
            }
            fn deadline(&self) -> Option<Duration> {
                <$t>::deadline(self)
            }
            fn finished(&self) -> bool {
                self.outcome().is_some()
            }
            fn progress(&self) -> Progress {
                $progress(self)
            }
        }
    };
}

impl_machine!(Upload, Upload::progress);
impl_machine!(Download, Download::progress);
// A command has no item progress to report.
impl_machine!(CommandExchange, |_: &CommandExchange| Progress::default());
impl_machine!(
    crate::link::param::ParamRead,
    |_: &crate::link::param::ParamRead| { Progress::default() }
);

impl Hub {
    /// The vehicle a mission transfer talks to, once heard: its autopilot
    /// (which decides the home item) and its ids.
    async fn mission_peer(
        &self,
        system_id: u8,
        wait: Duration,
    ) -> Result<(MavAutopilot, Ids), MissionError> {
        let vehicle = self.wait_for_vehicle(system_id, wait).await.map_err(|_| {
            MissionError::UnknownVehicle {
                system_id,
                signing: self.signing_note(),
            }
        })?;
        let autopilot = vehicle
            .heartbeat
            .map(|h| h.autopilot)
            .unwrap_or(MavAutopilot::MAV_AUTOPILOT_GENERIC);
        Ok((autopilot, Ids::new(system_id, vehicle.component_id)))
    }

    /// Runs one state machine to completion against `system_id` and hands
    /// it back.
    ///
    /// The machine's messages are fed on the receive path itself (see
    /// [`Handler`]): a MISSION_REQUEST is answered by the task that
    /// received it, with no per-item wake-up of this task (on a
    /// multi-threaded runtime that hand-off crossed threads, and cost more
    /// than the protocol). Progress is published from there too. This task
    /// only runs the timers and wakes once the machine is finished.
    async fn drive<M: Machine + Send + 'static>(
        &self,
        system_id: u8,
        mut machine: M,
        start: impl FnOnce(&mut M, Duration) -> Vec<Msg>,
        progress: Option<&watch::Sender<Progress>>,
    ) -> Result<M, MissionError> {
        let first = start(&mut machine, self.now());
        let shared = Arc::new(Mutex::new(machine));
        let done = Arc::new(tokio::sync::Notify::new());
        let handler: Handler = {
            let (shared, done) = (shared.clone(), done.clone());
            let progress = progress.cloned();
            Arc::new(move |ib: &Inbound| {
                let mut m = shared.lock().expect("machine lock");
                if m.finished() {
                    return Vec::new();
                }
                let out = m.on_message(&ib.header, &ib.msg, ib.at);
                if let Some(p) = &progress {
                    // Wakes a watcher only when an item was handed over.
                    let now = m.progress();
                    p.send_if_modified(|old| std::mem::replace(old, now) != now);
                }
                if m.finished() {
                    done.notify_one();
                }
                out
            })
        };
        // Registered before the first send so no reply can slip past.
        let sub = self.subscribe_vehicle(system_id, handler);
        for m in &first {
            if !self.send_to(system_id, m).await {
                return Err(MissionError::UnknownVehicle {
                    system_id,
                    signing: self.signing_note(),
                });
            }
        }
        loop {
            let deadline = {
                let m = shared.lock().expect("machine lock");
                if m.finished() {
                    break;
                }
                m.deadline()
            };
            let Some(deadline) = deadline else { break };
            let wake = self.inner.start + deadline;
            tokio::select! {
                _ = done.notified() => {}
                _ = tokio::time::sleep_until(tokio::time::Instant::from_std(wake)) => {}
            }
            // The machine ignores a tick before its deadline (which each
            // answered request pushes back).
            let out = shared.lock().expect("machine lock").on_tick(self.now());
            for m in &out {
                self.send_to(system_id, m).await;
            }
            if let Some(p) = progress {
                p.send_replace(shared.lock().expect("machine lock").progress());
            }
        }
        if let Some(p) = progress {
            p.send_replace(shared.lock().expect("machine lock").progress());
        }
        // Unregistering drops the handler, the only other owner.
        drop(sub);
        let machine = Arc::try_unwrap(shared)
            .ok()
            .expect("the handler is gone once unregistered")
            .into_inner()
            .expect("machine lock");
        Ok(machine)
    }

    /// Uploads a mission (items without home; for ArduPilot the home item is
    /// added). Progress counts items of the mission as stored.
    pub async fn upload(
        &self,
        system_id: u8,
        mission: &Mission,
        options: UploadOptions,
        progress: Option<&watch::Sender<Progress>>,
    ) -> Result<UploadReport, MissionError> {
        let (autopilot, target) = self
            .mission_peer(system_id, crate::timing::secs(options.wait_vehicle_s))
            .await?;
        let stored = with_home(&mission.items, autopilot, mission.home);
        // ArduPilot stores its own home as item 0: compare the rest.
        let skip =
            usize::from(crate::link::transfer::home_is_item_zero(autopilot)).min(stored.len());
        let attempts = self.inner.settings.mission.upload_attempts.max(1);
        let mut attempt = 0;
        // Re-sends of every attempt (a report counts them all).
        let mut resends = 0;
        let started = Instant::now();
        loop {
            attempt += 1;
            let up = Upload::new(
                self.inner.own,
                target,
                &stored,
                options.mission_type,
                self.inner.settings.mission.clone(),
            )
            .map_err(|e| match e {
                // `to_wire` numbers by sequence; messages count from 1
                // after home (`item_label`).
                MissionError::BadItem { number, detail } => MissionError::BadItem {
                    number: (number + 1).saturating_sub(skip),
                    detail,
                },
                e => e,
            })?;
            let mut up = self
                .drive(system_id, up, |m, now| m.start(now), progress)
                .await?;
            resends += up.resends();
            let outcome = up
                .take_outcome()
                .unwrap_or(Err(MissionError::LinkClosed { system_id }));
            let last = attempt >= attempts;
            let mut report = match outcome {
                Ok(r) => r,
                Err(e @ (MissionError::Timeout { .. } | MissionError::Unconfirmed { .. }))
                    if up.all_items_sent() =>
                {
                    // Every item went out but no ACCEPTED came: it may just
                    // have been lost (ArduPilot does not repeat it, and
                    // answers a later item with MAV_MISSION_ERROR). The
                    // vehicle's own copy decides, with or without
                    // `verify`: a download is the only way to know.
                    let t = Instant::now();
                    let got = self
                        .download_raw(system_id, target, options.mission_type, None)
                        .await;
                    match got {
                        Ok((got, mut stats))
                            if verify(
                                system_id,
                                &stored[skip..],
                                got.get(skip..).unwrap_or(&[]),
                            )
                            .is_ok() =>
                        {
                            stats.elapsed = t.elapsed();
                            UploadReport {
                                system_id,
                                items: stored.len(),
                                item_sends: up.item_sends(),
                                resends: 0,
                                confirmed_by_download: true,
                                attempts: attempt,
                                srtt: up.srtt(),
                                transfer: Duration::ZERO,
                                readback: Some(stats),
                            }
                        }
                        _ if !last => continue,
                        _ => return Err(e),
                    }
                }
                // The vehicle gave up on the transfer (its own timeout):
                // OPERATION_CANCELLED, or — that ACK lost — MAV_MISSION_ERROR,
                // ArduPilot's answer to an item once it is no longer
                // receiving. A fresh attempt starts over; a vehicle that
                // really fails with ERROR fails every attempt.
                Err(MissionError::Rejected {
                    nack:
                        MissionNack::OperationCancelled
                        | MissionNack::InvalidSequence
                        | MissionNack::Error,
                    ..
                }) if !last => continue,
                // Silent on the mission but still sending telemetry: the
                // vehicle most likely abandoned the upload and its
                // cancelling ACK was lost. A vehicle that is silent
                // altogether is reported at once.
                Err(MissionError::Timeout { .. }) if !last && self.heard_recently(system_id) => {
                    continue;
                }
                Err(e) => return Err(e),
            };
            report.attempts = attempt;
            report.resends = resends;
            // The transfer itself: from the first COUNT to the outcome,
            // a confirming download included, a verifying one not.
            report.transfer = started.elapsed();
            if options.verify && !report.confirmed_by_download {
                // The mission is stored: a read-back lost on the link is
                // retried, and never said to have left the old mission.
                let t = Instant::now();
                let (got, mut stats) = self
                    .download_raw(system_id, target, options.mission_type, None)
                    .await
                    .map_err(|e| match e {
                        MissionError::Timeout { .. } | MissionError::LinkClosed { .. } => {
                            MissionError::Readback {
                                system_id,
                                attempts: self.inner.settings.mission.upload_attempts.max(1),
                                detail: e.to_string(),
                            }
                        }
                        e => e,
                    })?;
                verify(system_id, &stored[skip..], got.get(skip..).unwrap_or(&[]))?;
                stats.elapsed = t.elapsed();
                report.readback = Some(stats);
            }
            return Ok(report);
        }
    }

    /// Whether any frame of `system_id` arrived within the last
    /// `ack_timeout_s` of the mission settings.
    fn heard_recently(&self, system_id: u8) -> bool {
        let window = self.inner.settings.mission.ack_timeout();
        self.vehicle(system_id)
            .is_some_and(|v| self.now().saturating_sub(v.last_seen) <= window)
    }

    /// Starts uploads of one mission per vehicle, all at once.
    pub fn upload_fleet(&self, jobs: Vec<(u8, Mission)>, options: UploadOptions) -> FleetUpload {
        let mut progress = std::collections::BTreeMap::new();
        let mut tasks = tokio::task::JoinSet::new();
        for (system_id, mission) in jobs {
            let (tx, rx) = watch::channel(Progress {
                done: 0,
                total: mission.items.len(),
            });
            progress.insert(system_id, rx);
            let hub = self.clone();
            tasks.spawn(async move {
                let r = hub.upload(system_id, &mission, options, Some(&tx)).await;
                (system_id, r)
            });
        }
        FleetUpload { progress, tasks }
    }

    /// Downloads the raw item list (home included), with what it took
    /// (`elapsed` left for the caller to set).
    async fn download_raw(
        &self,
        system_id: u8,
        target: Ids,
        mission_type: MavMissionType,
        progress: Option<&watch::Sender<Progress>>,
    ) -> Result<(Vec<crate::mission::MissionItem>, TransferStats), MissionError> {
        // A download changes nothing on the vehicle: one that timed out in
        // its items (more re-requests per item than an upload already,
        // see `download`) starts again while the link still carries
        // telemetry. A vehicle that never answers the list is reported.
        let settings = self.inner.settings.mission.clone();
        let attempts = self.inner.settings.mission.upload_attempts.max(1);
        let mut stats = TransferStats::default();
        // ArduPilot answers any item request on its own: several in
        // flight make a lost exchange cost one timeout per window.
        let ardupilot = self
            .vehicle(system_id)
            .and_then(|v| v.heartbeat)
            .is_some_and(|h| h.autopilot == MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
        let window = if ardupilot {
            crate::link::download::ARDUPILOT_WINDOW
        } else {
            1
        };
        loop {
            stats.attempts += 1;
            let d = Download::new(self.inner.own, target, mission_type, settings.clone())
                .with_window(window);
            let mut d = self
                .drive(system_id, d, |m, now| m.start(now), progress)
                .await?;
            stats.resends += d.resends();
            stats.srtt = d.srtt().or(stats.srtt);
            match d
                .take_outcome()
                .unwrap_or(Err(MissionError::LinkClosed { system_id }))
            {
                Err(MissionError::Timeout { phase, .. })
                    if phase.contains("item")
                        && stats.attempts < attempts
                        && self.heard_recently(system_id) =>
                {
                    continue;
                }
                r => return r.map(|items| (items, stats)),
            }
        }
    }

    /// Downloads a vehicle's mission; for ArduPilot item 0 becomes the home.
    pub async fn download(
        &self,
        system_id: u8,
        wait_vehicle: Duration,
        progress: Option<&watch::Sender<Progress>>,
    ) -> Result<Mission, MissionError> {
        Ok(self
            .download_reported(system_id, wait_vehicle, progress)
            .await?
            .0)
    }

    /// [`Self::download`], with the time it took (from the list request,
    /// the wait for the vehicle not included) and its re-requests.
    pub async fn download_reported(
        &self,
        system_id: u8,
        wait_vehicle: Duration,
        progress: Option<&watch::Sender<Progress>>,
    ) -> Result<(Mission, TransferStats), MissionError> {
        let (autopilot, target) = self.mission_peer(system_id, wait_vehicle).await?;
        let t = Instant::now();
        let (items, mut stats) = self
            .download_raw(
                system_id,
                target,
                MavMissionType::MAV_MISSION_TYPE_MISSION,
                progress,
            )
            .await?;
        stats.elapsed = t.elapsed();
        let (home, items) = split_home(items, autopilot);
        Ok((Mission { home, items }, stats))
    }

    /// Sends a command and waits for its acknowledgement.
    pub async fn command(
        &self,
        system_id: u8,
        spec: CommandSpec,
    ) -> Result<CommandOk, CommandError> {
        let command = spec.command();
        let component = self.vehicle(system_id).map(|v| v.component_id).unwrap_or(1);
        let c = CommandExchange::new(
            self.inner.own,
            Ids::new(system_id, component),
            spec,
            self.inner.settings.command.clone(),
        );
        let mut c = match self.drive(system_id, c, |m, now| m.start(now), None).await {
            Ok(c) => c,
            Err(_) => return Err(CommandError::NotConnected { system_id, command }),
        };
        c.take_outcome()
            .unwrap_or(Err(CommandError::Cancelled { system_id, command }))
    }

    /// Sets a flight mode by name ("GUIDED", "AUTO", "AUTO.MISSION"...),
    /// with the mode numbers of the vehicle's autopilot (PX4 if its
    /// HEARTBEAT says so, else ArduCopter).
    pub async fn set_mode(&self, system_id: u8, name: &str) -> Result<CommandOk, CommandError> {
        let family = match self.vehicle(system_id).and_then(|v| v.heartbeat) {
            Some(h) if h.autopilot == MavAutopilot::MAV_AUTOPILOT_PX4 => ModeFamily::Px4,
            _ => ModeFamily::ArduCopter,
        };
        let number = mode_number(family, name)?;
        self.command(system_id, set_mode(number)).await
    }

    /// Reads named parameters; a name the vehicle never answers for (it
    /// has no such parameter) comes back as `None`.
    pub async fn read_params(
        &self,
        system_id: u8,
        names: &[&str],
    ) -> Result<Vec<(String, Option<f32>)>, MissionError> {
        let component = self.vehicle(system_id).map_or(1, |v| v.component_id);
        let cmd = &self.inner.settings.command;
        let r = crate::link::param::ParamRead::new(
            Ids::new(system_id, component),
            names,
            crate::timing::secs(cmd.ack_timeout_s.max(0.5)),
            cmd.retries,
        );
        let r = self
            .drive(system_id, r, |m, now| m.start(now), None)
            .await?;
        Ok(r.values())
    }
}
