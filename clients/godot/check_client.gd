# Headless check of mdcad_client.gd against a running daemon (used by tests/system/test_clients.py):
#   MDCAD_HOST=127.0.0.1 MDCAD_PORT=7110 MDCAD_COUNT=20 godot3-server --path clients/godot -s check_client.gd
# Builds a Skeleton with the 17 bones, lets the client node fit its rests and move it, and prints per
# pose how far each bone's global position lies from the POSE's joint (mapped into Godot's frame).
extends SceneTree

var client
var skeleton
var want = 20
var seen = 0
var deadline = 0.0


func _init():
	want = int(OS.get_environment("MDCAD_COUNT")) if OS.get_environment("MDCAD_COUNT") != "" else 20
	deadline = OS.get_ticks_msec() / 1000.0 + 120.0
	skeleton = Skeleton.new()
	var script = load("res://mdcad_client.gd")
	for i in range(script.BONES.size()):
		skeleton.add_bone(script.BONES[i])
		if script.PARENT[i] >= 0:
			skeleton.set_bone_parent(i, script.PARENT[i])
	client = script.new()
	client.host = OS.get_environment("MDCAD_HOST") if OS.get_environment("MDCAD_HOST") != "" else "127.0.0.1"
	client.port = int(OS.get_environment("MDCAD_PORT")) if OS.get_environment("MDCAD_PORT") != "" else 7110
	client.fit_rest = true
	client.skeleton = skeleton
	get_root().add_child(skeleton)
	get_root().add_child(client)


func _idle(_delta):
	if client.poses_received > seen:
		seen = client.poses_received
		var msg = client.last_pose
		if msg.get("lost", true) or not msg.has("bones"):
			print("GODOT_POSE seq=%d lost" % int(msg["seq"]))
		else:
			var worst = 0.0
			for i in range(client.BONES.size()):
				var jn = client.BONE_JOINT[i]
				if jn == "":
					continue
				var at = skeleton.get_bone_global_pose(i).origin
				worst = max(worst, at.distance_to(client.to_godot(msg["joints"][jn])))
			var hips = skeleton.get_bone_global_pose(0).origin
			print("GODOT_POSE seq=%d joint_err_mm=%.3f hips=%.4f,%.4f,%.4f" % [int(msg["seq"]), 1000.0 * worst, hips.x, hips.y, hips.z])
	if seen >= want:
		print("GODOT_DONE poses=%d" % seen)
		quit(0)
	elif OS.get_ticks_msec() / 1000.0 > deadline:
		print("GODOT_TIMEOUT poses=%d" % seen)
		quit(1)
	return false
